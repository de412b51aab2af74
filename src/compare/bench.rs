//! The comparison table runner behind `medsurf bench`: every method runs on the same noisy
//! mesh, each result is measured against the clean mesh with the nine metrics of Hurtado
//! (2018), chapter 6, and the rows are printed as the thesis' Tables 7.10-7.16 are (one row per
//! method, the metrics as columns, plus seconds), the best value of each column marked.
//!
//! The runner is independent of how the metrics are computed: [`run_bench`] takes the metric
//! function, so the same code serves the CLI (with [`crate::metrics`]) and tests.

use super::{CompareError, find, resolve};
use crate::mesh::TriMesh;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// Column titles of the nine metrics, in the thesis' order.
pub const METRIC_NAMES: [&str; 9] = [
    "Mean Vertex Distance",
    "L2 Vertex Based",
    "Mean Quadric",
    "MSAE",
    "L2 Normal Based",
    "Tangential",
    "Mean Discrete Curvature",
    "Area Error",
    "Volume Error",
];

/// Short keys of the metric columns (CSV header, JSON keys).
pub const METRIC_KEYS: [&str; 9] = [
    "mean_vertex_distance",
    "l2_vertex",
    "mean_quadric",
    "msae_deg",
    "l2_normal",
    "tangential",
    "mean_curvature",
    "area_error",
    "volume_error",
];

/// One method to run: its name and its parameter overrides.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodRun {
    pub name: String,
    pub overrides: BTreeMap<String, f64>,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub method: String,
    /// Wall-clock seconds of the denoising (not of the metrics).
    pub seconds: f64,
    /// The nine metrics, in [`METRIC_KEYS`] order; NaN where the method failed.
    pub metrics: [f64; 9],
    /// The error, when the method failed (the table goes on with the other methods).
    pub error: Option<String>,
    /// The parameters used (resolved, `None` = computed from the mesh).
    pub params: BTreeMap<String, Option<f64>>,
    /// The denoised mesh (for pictures), when the method succeeded.
    #[serde(skip)]
    pub mesh: Option<TriMesh>,
}

/// The whole table; `reference` is the row of the undenoised noisy input (not ranked).
#[derive(Debug, Clone, Serialize)]
pub struct BenchTable {
    pub title: String,
    pub reference: Option<BenchRow>,
    pub rows: Vec<BenchRow>,
}

/// Checks method names and parameters of all runs before anything runs.
pub fn validate_runs(runs: &[MethodRun]) -> Result<(), CompareError> {
    for r in runs {
        resolve(find(&r.name)?, &r.overrides)?;
    }
    Ok(())
}

/// Runs each method on a copy of `noisy` and measures it against `clean` with `metrics`.
/// Methods run one after another (each is parallel inside), so the seconds are comparable.
pub fn run_bench<F>(
    title: &str,
    clean: &TriMesh,
    noisy: &TriMesh,
    runs: &[MethodRun],
    metrics: F,
) -> Result<BenchTable, CompareError>
where
    F: Fn(&TriMesh, &TriMesh) -> Result<[f64; 9], String>,
{
    validate_runs(runs)?;
    let reference = Some(BenchRow {
        method: "(noisy input)".into(),
        seconds: 0.0,
        metrics: metrics(noisy, clean).unwrap_or([f64::NAN; 9]),
        error: None,
        params: BTreeMap::new(),
        mesh: Some(noisy.clone()),
    });
    let mut rows = Vec::with_capacity(runs.len());
    for r in runs {
        let m = find(&r.name)?;
        let params = resolve(m, &r.overrides)?;
        let mut mesh = noisy.clone();
        tracing::info!("bench: running {}", r.name);
        let t = Instant::now();
        let res = m.run(&mut mesh, &params);
        let seconds = t.elapsed().as_secs_f64();
        let (vals, error) = match &res {
            Ok(()) => match metrics(&mesh, clean) {
                Ok(v) => (v, None),
                Err(e) => ([f64::NAN; 9], Some(format!("metrics: {e}"))),
            },
            Err(e) => ([f64::NAN; 9], Some(e.to_string())),
        };
        let mesh = res.is_ok().then_some(mesh);
        rows.push(BenchRow {
            method: r.name.clone(),
            seconds,
            metrics: vals,
            error,
            params: params.iter().map(|(k, v)| (k.to_string(), v)).collect(),
            mesh,
        });
    }
    Ok(BenchTable {
        title: title.to_string(),
        reference,
        rows,
    })
}

/// Index of the best (smallest finite) row per column: the nine metrics, then seconds.
pub fn best_per_column(rows: &[BenchRow]) -> [Option<usize>; 10] {
    let mut best = [None; 10];
    for (c, b) in best.iter_mut().enumerate() {
        let val = |r: &BenchRow| if c < 9 { r.metrics[c] } else { r.seconds };
        let mut cur: Option<(usize, f64)> = None;
        for (i, r) in rows.iter().enumerate() {
            let v = val(r);
            if v.is_finite() && cur.is_none_or(|(_, x)| v < x) {
                cur = Some((i, v));
            }
        }
        *b = cur.map(|(i, _)| i);
    }
    best
}

/// A number as the thesis prints it: six decimals, scientific notation below 1e-3.
pub fn fmt_value(x: f64) -> String {
    if !x.is_finite() {
        "n/a".into()
    } else if x == 0.0 || x.abs() >= 1e-3 {
        format!("{x:.6}")
    } else {
        format!("{x:.3e}")
    }
}

impl BenchTable {
    /// Markdown table; the best value of each column in bold, failures listed below.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        if !self.title.is_empty() {
            s += &format!("**{}**\n\n", self.title);
        }
        s += "| method |";
        for n in METRIC_NAMES {
            s += &format!(" {n} |");
        }
        s += " seconds |\n|---|";
        s += &"---:|".repeat(10);
        s += "\n";
        let best = best_per_column(&self.rows);
        let row = |s: &mut String, r: &BenchRow, idx: Option<usize>| {
            *s += &format!("| {} |", r.method);
            for (c, &b) in best.iter().enumerate() {
                let v = if c < 9 { r.metrics[c] } else { r.seconds };
                let text = if c == 9 {
                    format!("{v:.3}")
                } else {
                    fmt_value(v)
                };
                if idx.is_some() && b == idx {
                    *s += &format!(" **{text}** |");
                } else {
                    *s += &format!(" {text} |");
                }
            }
            *s += "\n";
        };
        if let Some(r) = &self.reference {
            row(&mut s, r, None);
        }
        for (i, r) in self.rows.iter().enumerate() {
            row(&mut s, r, Some(i));
        }
        for r in &self.rows {
            if let Some(e) = &r.error {
                s += &format!("\n{}: failed: {e}\n", r.method);
            }
        }
        s
    }

    /// CSV: a header, one line per row, then a line `best` naming the best method per column.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("method");
        for k in METRIC_KEYS {
            s += &format!(",{k}");
        }
        s += ",seconds,error\n";
        let row = |s: &mut String, r: &BenchRow| {
            *s += &r.method;
            for v in r.metrics {
                *s += &format!(",{v:e}");
            }
            let err = r.error.as_deref().unwrap_or("").replace(['"', ','], " ");
            *s += &format!(",{:.6},{err}\n", r.seconds);
        };
        if let Some(r) = &self.reference {
            row(&mut s, r);
        }
        for r in &self.rows {
            row(&mut s, r);
        }
        s += "best";
        for b in best_per_column(&self.rows) {
            s += &format!(",{}", b.map(|i| self.rows[i].method.as_str()).unwrap_or(""));
        }
        s += ",\n";
        s
    }

    /// JSON: the table with `best` (column key -> method name).
    pub fn to_json(&self) -> String {
        let best = best_per_column(&self.rows);
        let mut bm = BTreeMap::new();
        for (c, b) in best.iter().enumerate() {
            let key = if c < 9 { METRIC_KEYS[c] } else { "seconds" };
            if let Some(i) = b {
                bm.insert(key, self.rows[*i].method.clone());
            }
        }
        let row = |r: &BenchRow| {
            let mut m = serde_json::Map::new();
            m.insert("method".into(), r.method.clone().into());
            m.insert("seconds".into(), r.seconds.into());
            for (k, v) in METRIC_KEYS.iter().zip(r.metrics) {
                m.insert(
                    (*k).into(),
                    if v.is_finite() {
                        v.into()
                    } else {
                        serde_json::Value::Null
                    },
                );
            }
            m.insert("error".into(), r.error.clone().into());
            m.insert(
                "params".into(),
                serde_json::to_value(&r.params).unwrap_or_default(),
            );
            serde_json::Value::Object(m)
        };
        let v = serde_json::json!({
            "title": self.title,
            "reference": self.reference.as_ref().map(row),
            "rows": self.rows.iter().map(row).collect::<Vec<_>>(),
            "best": bm,
        });
        serde_json::to_string_pretty(&v).unwrap_or_default()
    }
}

/// Reads the `--params` YAML: a map from method name to a map of parameter overrides, e.g.
/// `sun: {threshold: 0.4, normal_iterations: 30}`. Names and values are checked.
pub fn parse_params_yaml(
    text: &str,
) -> Result<BTreeMap<String, BTreeMap<String, f64>>, CompareError> {
    let map: BTreeMap<String, Option<BTreeMap<String, f64>>> = serde_saphyr::from_str(text)
        .map_err(|e| CompareError::ParseParam {
            text: "YAML parameter file".into(),
            reason: e.to_string(),
        })?;
    let mut out = BTreeMap::new();
    for (method, params) in map {
        let m = find(&method)?;
        let params = params.unwrap_or_default();
        resolve(m, &params)?;
        out.insert(method, params);
    }
    Ok(out)
}
