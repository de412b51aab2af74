//! Cohorts: one pipeline over a table of subjects, each with its own input volume and `--set`
//! overrides. `medsurf batch` runs a [`Plan`] on one machine; the Snakemake workflow under
//! `workflow/` reads the same plan (`medsurf batch --plan`) and runs one `medsurf run` per
//! subject, so both ways parse, check and resolve the table here.
//!
//! The table is tab-separated with a header row. `subject` and `input` are required; every other
//! column is named `STAGE.PARAM` and overrides that parameter for its row, as `--set` does (an
//! empty cell keeps the pipeline's value). Lines starting with `#` are comments, blank lines are
//! skipped, and relative inputs are relative to the table's folder. Subject `S` writes
//! `OUTDIR/S.ply` and `OUTDIR/S.report.json`; [`summary_row`] condenses a report into one line of
//! `OUTDIR/summary.tsv`.

use super::report::file_stamp;
use super::{Pipeline, PipelineError, RunOverrides, resolve};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Why a table (or the pipeline it is run with) cannot be planned (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("cannot read the table {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A problem with one line of the table.
    #[error("{path}: line {line}: {message}")]
    Table {
        path: PathBuf,
        line: u64,
        message: String,
    },
    /// A row's overrides make the pipeline invalid (e.g. a value out of range).
    #[error("{path}: line {line} (subject `{subject}`): {source}")]
    Row {
        path: PathBuf,
        line: u64,
        subject: String,
        source: Box<PipelineError>,
    },
    /// The pipeline file itself is invalid.
    #[error(transparent)]
    Pipeline(Box<PipelineError>),
    #[error("{path}: the table has no subjects (only a header)")]
    Empty { path: PathBuf },
}

impl From<PipelineError> for BatchError {
    fn from(e: PipelineError) -> BatchError {
        BatchError::Pipeline(Box::new(e))
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// 1-based line in the table file.
    pub line: u64,
    pub subject: String,
    /// As written in the table.
    pub input: String,
    /// `STAGE.PARAM=VALUE` for each non-empty override cell, in column order.
    pub sets: Vec<String>,
}

/// A parsed table: its override columns (`STAGE.PARAM`), the header's line, and the rows.
#[derive(Debug, Clone)]
pub struct Table {
    pub path: PathBuf,
    pub header_line: u64,
    pub overrides: Vec<String>,
    pub rows: Vec<Row>,
}

/// Whether `name` can be a file name on every platform and in a Snakemake wildcard: ASCII
/// letters, digits, `_`, `-` and `.`, not starting with `.` or `-`, at most 100 characters.
fn check_subject(name: &str) -> Result<(), String> {
    let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    let why = if name.len() > 100 {
        Some("it is longer than 100 characters")
    } else if name.starts_with(['.', '-']) {
        Some("it starts with `.` or `-`")
    } else if !name.chars().all(allowed) {
        Some("it has characters other than letters, digits, `_`, `-` and `.`")
    } else {
        None
    };
    match why {
        Some(why) => Err(format!(
            "subject `{name}` cannot name the output files: {why}; use letters, digits, `_`, `-` and `.` (not first)"
        )),
        None => Ok(()),
    }
}

/// The 1-based line a record starts on. The csv reader's position of a record is where it began
/// to read it, before the blank and comment lines it skipped; those are skipped here too.
fn line_at(bytes: &[u8], pos: Option<&csv::Position>) -> u64 {
    let mut start = pos.map_or(0, |p| p.byte() as usize).min(bytes.len());
    loop {
        let rest = &bytes[start..];
        let len = rest.iter().position(|&b| b == b'\n').map(|i| i + 1);
        let text = &rest[..len.unwrap_or(rest.len())];
        let blank = text.iter().all(|b| b.is_ascii_whitespace());
        match len {
            Some(len) if blank || text.starts_with(b"#") => start += len,
            _ => break,
        }
    }
    1 + bytes[..start].iter().filter(|&&b| b == b'\n').count() as u64
}

impl Table {
    /// Reads and checks a table: the header (required columns, no duplicates, override columns
    /// shaped `STAGE.PARAM`), every row (as many fields as the header, non-empty subject and
    /// input, subject names safe as file names and unique, also ignoring case).
    pub fn read(path: &Path) -> Result<Table, BatchError> {
        let bytes = std::fs::read(path).map_err(|source| BatchError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let at = |line: u64, message: String| BatchError::Table {
            path: path.to_path_buf(),
            line,
            message,
        };
        let mut reader = csv::ReaderBuilder::new()
            .delimiter(b'\t')
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(bytes.as_slice());
        let header = reader
            .headers()
            .map_err(|e| {
                at(
                    line_at(&bytes, e.position()),
                    format!("cannot read the header: {e}"),
                )
            })?
            .clone();
        let header_line = line_at(&bytes, header.position());
        let Columns {
            subject: subject_col,
            input: input_col,
            overrides,
        } = columns(&header, |m| at(header_line, m))?;
        let mut rows: Vec<Row> = Vec::new();
        let mut seen: HashMap<String, u64> = HashMap::new();
        for record in reader.records() {
            let record = record.map_err(|e| {
                let line = line_at(&bytes, e.position());
                match e.kind() {
                    csv::ErrorKind::UnequalLengths {
                        expected_len, len, ..
                    } => at(
                        line,
                        format!(
                            "{len} fields, but the header has {expected_len}; fields are separated by tabs (leave a cell empty to keep the pipeline's value)"
                        ),
                    ),
                    _ => at(line, e.to_string()),
                }
            })?;
            let line = line_at(&bytes, record.position());
            let cell = |i: usize| record.get(i).unwrap_or("");
            let subject = cell(subject_col).to_string();
            let input = cell(input_col).to_string();
            if subject.is_empty() {
                return Err(at(line, "the `subject` cell is empty".into()));
            }
            check_subject(&subject).map_err(|m| at(line, m))?;
            if input.is_empty() {
                return Err(at(
                    line,
                    format!("subject `{subject}`: the `input` cell is empty"),
                ));
            }
            if let Some(first) = seen.insert(subject.to_ascii_lowercase(), line) {
                let same = rows
                    .iter()
                    .find(|r| r.line == first)
                    .map(|r| r.subject.as_str())
                    .unwrap_or("");
                let case = if same == subject {
                    String::new()
                } else {
                    format!(
                        " (as `{same}`: names differing only in case would share files on some systems)"
                    )
                };
                return Err(at(
                    line,
                    format!(
                        "subject `{subject}` is already on line {first}{case}; every subject needs its own name"
                    ),
                ));
            }
            let sets = overrides
                .iter()
                .filter(|(i, _)| !cell(*i).is_empty())
                .map(|(i, n)| format!("{n}={}", cell(*i)))
                .collect();
            rows.push(Row {
                line,
                subject,
                input,
                sets,
            });
        }
        if rows.is_empty() {
            return Err(BatchError::Empty {
                path: path.to_path_buf(),
            });
        }
        Ok(Table {
            path: path.to_path_buf(),
            header_line,
            overrides: overrides.into_iter().map(|(_, n)| n).collect(),
            rows,
        })
    }
}

/// The columns of a table's header: `subject` and `input` (their indices) and the `STAGE.PARAM`
/// override columns (index, name); names non-empty and distinct. `at` makes the error.
fn columns(
    header: &csv::StringRecord,
    at: impl Fn(String) -> BatchError,
) -> Result<Columns, BatchError> {
    let names: Vec<&str> = header.iter().collect();
    if names.iter().all(|n| n.is_empty()) {
        return Err(at(
            "the table is empty; its first line must name the columns, e.g. `subject<TAB>input<TAB>threshold.lower`".into(),
        ));
    }
    let find = |name: &str| names.iter().position(|n| *n == name);
    for (i, n) in names.iter().enumerate() {
        if n.is_empty() {
            return Err(at(format!("column {} has no name (a stray tab?)", i + 1)));
        }
        if names[..i].contains(n) {
            return Err(at(format!("two columns are called `{n}`")));
        }
    }
    let (Some(subject_col), Some(input_col)) = (find("subject"), find("input")) else {
        let missing = if find("subject").is_none() {
            "subject"
        } else {
            "input"
        };
        let hint = if names.len() == 1 && names[0].contains([',', ' ', ';']) {
            "; the columns are separated by tabs, and this header has none"
        } else {
            ""
        };
        return Err(at(format!(
            "no `{missing}` column: the header must name `subject` and `input` (tab-separated), then any `STAGE.PARAM` override columns{hint}"
        )));
    };
    let mut overrides = Vec::new();
    for (i, n) in names.iter().enumerate() {
        if i == subject_col || i == input_col {
            continue;
        }
        if !n.contains('.') || n.starts_with('.') || n.ends_with('.') {
            return Err(at(format!(
                "column `{n}` is neither `subject`, `input` nor a `STAGE.PARAM` override (e.g. `threshold.lower`)"
            )));
        }
        overrides.push((i, n.to_string()));
    }
    Ok(Columns {
        subject: subject_col,
        input: input_col,
        overrides,
    })
}

/// The columns of a table: indices of `subject` and `input`, and the override columns (index,
/// `STAGE.PARAM`).
struct Columns {
    subject: usize,
    input: usize,
    overrides: Vec<(usize, String)>,
}

/// One subject, resolved: its pipeline with the row's input, outputs and overrides applied.
#[derive(Debug, Clone)]
pub struct Job {
    pub subject: String,
    /// Its line in the table.
    pub line: u64,
    /// The `--set` overrides of the row.
    pub sets: Vec<String>,
    /// The pipeline as `medsurf run PIPELINE --input .. --output .. --report .. --set ..` would
    /// run it.
    pub pipeline: Pipeline,
}

/// Whether a subject's outputs are up to date.
#[derive(Debug, Clone, PartialEq)]
pub enum Freshness {
    /// The surface and an `ok` report exist, with the same `params_sha256`, input size and
    /// input modification time.
    UpToDate,
    /// Why the subject must run.
    Stale(String),
}

/// What the Snakemake workflow needs of a job (one JSON line of `medsurf batch --plan`).
#[derive(Debug, Clone, Serialize)]
pub struct PlanLine {
    pub subject: String,
    pub line: u64,
    pub input: String,
    pub output: String,
    pub report: String,
    pub sets: Vec<String>,
    pub params_sha256: String,
    /// Values (voxels, times frames) the input's header declares, `null` when unreadable.
    pub voxels: Option<u64>,
    /// Files the run writes besides the report (a run that fails leaves the ones an earlier run
    /// wrote as they were).
    pub writes: Vec<String>,
}

impl Job {
    /// The surface written to `OUTDIR/<subject>.ply`.
    pub fn output(&self) -> &Path {
        &self.pipeline.output
    }

    /// The report `OUTDIR/<subject>.report.json`.
    pub fn report(&self) -> &Path {
        &self.pipeline.report
    }

    /// Files the run writes besides its report.
    pub fn writes(&self) -> Vec<PathBuf> {
        self.pipeline
            .written_files()
            .into_iter()
            .filter(|(stage, _)| stage != "report")
            .map(|(_, p)| p)
            .collect()
    }

    /// The skip rule of `medsurf batch`: up to date when the surface exists and the report says
    /// `ok` with this job's `params_sha256` and the input's current size and modification time.
    pub fn freshness(&self) -> Freshness {
        let stale = |why: &str| Freshness::Stale(why.to_string());
        if !self.output().is_file() {
            return stale("no surface yet");
        }
        let Some(report) = read_report(self.report()) else {
            return stale("no readable report");
        };
        if report["status"] != "ok" {
            return stale("the last run failed");
        }
        if report["params_sha256"].as_str() != Some(self.pipeline.params_hash().as_str()) {
            return stale("the parameters changed (params_sha256)");
        }
        let Some((bytes, mtime)) = file_stamp(&self.pipeline.input) else {
            return stale("the input cannot be read");
        };
        if report["input_bytes"].as_u64() != Some(bytes)
            || report["input_mtime_ns"].as_u64() != Some(mtime)
        {
            return stale("the input changed (size or modification time)");
        }
        Freshness::UpToDate
    }

    /// The job as the Snakemake workflow reads it.
    pub fn plan_line(&self) -> PlanLine {
        let s = |p: &Path| p.display().to_string();
        PlanLine {
            subject: self.subject.clone(),
            line: self.line,
            input: s(&self.pipeline.input),
            output: s(self.output()),
            report: s(self.report()),
            sets: self.sets.clone(),
            params_sha256: self.pipeline.params_hash(),
            voxels: crate::volume::read::header_values(&self.pipeline.input),
            writes: self.writes().iter().map(|p| s(p)).collect(),
        }
    }
}

/// A table resolved against a pipeline and an output folder: one [`Job`] per row.
#[derive(Debug, Clone)]
pub struct Plan {
    pub table: Table,
    pub outdir: PathBuf,
    pub jobs: Vec<Job>,
}

impl Plan {
    /// Reads the table and the pipeline and resolves every row, checking everything before any
    /// voxel is read: the pipeline, the override columns (as `--set` checks them, also where
    /// every cell is empty), each row's values, and that no two subjects write the same file.
    pub fn new(table: &Path, pipeline: &Path, outdir: &Path) -> Result<Plan, BatchError> {
        let table = Table::read(table)?;
        let text = std::fs::read_to_string(pipeline).map_err(|source| PipelineError::Read {
            path: pipeline.to_path_buf(),
            source,
        })?;
        let base = table.path.parent().unwrap_or(Path::new(""));
        let overrides = |row: &Row, sets: Vec<String>| RunOverrides {
            input: Some(resolve(base, Path::new(&row.input))),
            output: Some(outdir.join(format!("{}.ply", row.subject))),
            report: Some(outdir.join(format!("{}.report.json", row.subject))),
            sets,
            ..RunOverrides::default()
        };
        // The pipeline as written: its own errors are not the table's.
        let plain = Pipeline::from_str(&text, pipeline, &overrides(&table.rows[0], Vec::new()))?;
        for column in &table.overrides {
            plain.check_set_key(column).map_err(|m| BatchError::Table {
                path: table.path.clone(),
                line: table.header_line,
                message: format!("column `{column}`: {m}"),
            })?;
        }
        let mut jobs = Vec::with_capacity(table.rows.len());
        for row in &table.rows {
            let p = Pipeline::from_str(&text, pipeline, &overrides(row, row.sets.clone()))
                .map_err(|e| match e {
                    PipelineError::Set { arg, message } => {
                        let (column, value) = arg.split_once('=').unwrap_or((&arg, ""));
                        BatchError::Table {
                            path: table.path.clone(),
                            line: row.line,
                            message: format!(
                                "subject `{}`, column `{column}`, value `{value}`: {message}",
                                row.subject
                            ),
                        }
                    }
                    source => BatchError::Row {
                        path: table.path.clone(),
                        line: row.line,
                        subject: row.subject.clone(),
                        source: Box::new(source),
                    },
                })?;
            jobs.push(Job {
                subject: row.subject.clone(),
                line: row.line,
                sets: row.sets.clone(),
                pipeline: p,
            });
        }
        let plan = Plan {
            table,
            outdir: outdir.to_path_buf(),
            jobs,
        };
        plan.check_collisions()?;
        Ok(plan)
    }

    /// `OUTDIR/summary.tsv`.
    pub fn summary_path(&self) -> PathBuf {
        self.outdir.join("summary.tsv")
    }

    /// No two subjects may write the same file (a `render` stage or a `write_ply` with a fixed
    /// `path` would be overwritten by each subject in turn), nor any the summary.
    fn check_collisions(&self) -> Result<(), BatchError> {
        let summary = self.summary_path();
        let mut owner: HashMap<PathBuf, &Job> = HashMap::new();
        for job in &self.jobs {
            for (stage, path) in job.pipeline.written_files() {
                let err = |message: String| BatchError::Table {
                    path: self.table.path.clone(),
                    line: job.line,
                    message,
                };
                if path == summary {
                    return Err(err(format!(
                        "stage `{stage}` of subject `{}` would write {}, the batch summary",
                        job.subject,
                        path.display()
                    )));
                }
                if let Some(other) = owner.get(&path)
                    && other.subject != job.subject
                {
                    let key = match job
                        .pipeline
                        .spec
                        .stages
                        .iter()
                        .find(|s| s.name() == stage)
                        .map(|s| s.kind())
                    {
                        Some("render") => "output",
                        _ => "path",
                    };
                    return Err(err(format!(
                        "subjects `{}` (line {}) and `{}` would both write {} (stage `{stage}`); give each row its own file with a `{stage}.{key}` column, or remove the stage from the pipeline",
                        other.subject,
                        other.line,
                        job.subject,
                        path.display()
                    )));
                }
                owner.insert(path, job);
            }
        }
        Ok(())
    }
}

/// A report file as JSON, `None` when missing or unreadable.
pub fn read_report(path: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The columns of `summary.tsv`, in order.
pub const SUMMARY_COLUMNS: [&str; 8] = [
    "subject",
    "status",
    "exit_code",
    "faces",
    "volume_mm3",
    "volume_change",
    "self_intersections",
    "seconds",
];

/// One line of `summary.tsv`. Empty cells are `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub subject: String,
    /// `ok` or `failed` (from the report), or `missing` (no report).
    pub status: String,
    pub exit_code: Option<u64>,
    /// Faces of the last surface the run made.
    pub faces: Option<u64>,
    /// Its enclosed volume (mm^3).
    pub volume_mm3: Option<f64>,
    /// Its volume against the marching-cubes surface, (V - V_mc) / V_mc.
    pub volume_change: Option<f64>,
    /// Crossing face pairs of the last surface measured.
    pub self_intersections: Option<u64>,
    /// The run's `total_seconds`.
    pub seconds: Option<f64>,
}

impl SummaryRow {
    /// A row for a subject without a report: `missing`, or a run that ended without one.
    pub fn without_report(subject: &str, status: &str, exit_code: Option<u64>) -> SummaryRow {
        SummaryRow {
            subject: subject.to_string(),
            status: status.to_string(),
            exit_code,
            faces: None,
            volume_mm3: None,
            volume_change: None,
            self_intersections: None,
            seconds: None,
        }
    }

    /// The cells, formatted (volumes to 0.001 mm^3, changes to 1e-6, seconds to 0.01 s).
    pub fn cells(&self) -> [String; 8] {
        fn opt<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
            v.map(f).unwrap_or_default()
        }
        [
            self.subject.clone(),
            self.status.clone(),
            opt(self.exit_code, |x| x.to_string()),
            opt(self.faces, |x| x.to_string()),
            opt(self.volume_mm3, |x| format!("{x:.3}")),
            opt(self.volume_change, |x| format!("{x:.6}")),
            opt(self.self_intersections, |x| x.to_string()),
            opt(self.seconds, |x| format!("{x:.2}")),
        ]
    }
}

/// Condenses a run report into a summary row: the last stage with a surface gives `faces`,
/// `volume_mm3` and `volume_change` (its `relative_to_marching_cubes`), the last with a count
/// gives `self_intersections`.
pub fn summary_row(subject: &str, report: &serde_json::Value) -> SummaryRow {
    let stages = report["stages"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    let last = |key: &str| stages.iter().rev().find(|s| !s[key].is_null());
    let surface = last("faces");
    SummaryRow {
        subject: subject.to_string(),
        status: report["status"].as_str().unwrap_or("missing").to_string(),
        exit_code: report["exit_code"].as_u64(),
        faces: surface.and_then(|s| s["faces"].as_u64()),
        volume_mm3: surface.and_then(|s| s["volume_mm3"].as_f64()),
        volume_change: surface.and_then(|s| s["relative_to_marching_cubes"].as_f64()),
        self_intersections: last("self_intersections")
            .and_then(|s| s["self_intersections"].as_u64()),
        seconds: report["total_seconds"].as_f64(),
    }
}

/// The summary as TSV text: a header, then one line per row.
pub fn summary_tsv(rows: &[SummaryRow]) -> Vec<u8> {
    let mut w = csv::WriterBuilder::new()
        .delimiter(b'\t')
        .from_writer(Vec::new());
    // Writing into memory cannot fail.
    let _ = w.write_record(SUMMARY_COLUMNS);
    for r in rows {
        let _ = w.write_record(r.cells());
    }
    w.into_inner().unwrap_or_default()
}

/// Writes `summary.tsv` atomically, and only if its content changed (so that a rerun that did
/// nothing leaves it untouched). Returns whether it was written.
pub fn write_summary(path: &Path, rows: &[SummaryRow]) -> std::io::Result<bool> {
    let bytes = summary_tsv(rows);
    if std::fs::read(path).is_ok_and(|old| old == bytes) {
        return Ok(false);
    }
    crate::io_util::write_bytes_atomic(path, &bytes)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subject_names() {
        for ok in ["s01", "sub-01_ses.2", "A", "_x"] {
            assert!(check_subject(ok).is_ok(), "{ok}");
        }
        for bad in [
            "../x",
            "a/b",
            ".hidden",
            "-rf",
            "a b",
            "ü",
            &"x".repeat(101),
        ] {
            assert!(check_subject(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn summary_from_a_report() {
        let report = serde_json::json!({
            "status": "failed", "exit_code": 3, "total_seconds": 1.234,
            "stages": [
                {"kind": "load"},
                {"kind": "marching_cubes", "faces": 100, "volume_mm3": 10.0,
                 "relative_to_marching_cubes": 0.0, "self_intersections": 0},
                {"kind": "denoise", "faces": 100, "volume_mm3": 9.5,
                 "relative_to_marching_cubes": -0.05, "self_intersections": 2},
                {"kind": "volume_check"}
            ]
        });
        let r = summary_row("s1", &report);
        assert_eq!(
            r.cells(),
            [
                "s1",
                "failed",
                "3",
                "100",
                "9.500",
                "-0.050000",
                "2",
                "1.23"
            ]
            .map(String::from)
        );
        let text = String::from_utf8(summary_tsv(&[
            r,
            SummaryRow::without_report("s2", "missing", None),
        ]))
        .unwrap();
        assert_eq!(
            text.lines().next().unwrap(),
            "subject\tstatus\texit_code\tfaces\tvolume_mm3\tvolume_change\tself_intersections\tseconds"
        );
        assert_eq!(text.lines().nth(2).unwrap(), "s2\tmissing\t\t\t\t\t\t");
    }
}
