//! The peer denoisers of Hurtado (2018), chapter 7, behind one interface, and the comparison
//! table runner ([`bench`]).
//!
//! Every method is a [`Method`]: a name (`laplacian`, `taubin`, `hc-laplacian`, `fleishman`,
//! `jones`, `sun`, `bilateral-normal`, `guided`, `l0`, `adaptive`), a list of documented
//! parameters ([`ParamSpec`]) with defaults from the thesis' parameter tables 7.1-7.8 (Fandisk
//! row, unless said otherwise) or the authors' recommendations, and a `run` that moves the
//! vertices of a [`TriMesh`] in place. No method changes the connectivity; all are
//! deterministic (fixed-order per-element updates, bit-identical for any thread count) and run
//! their per-vertex / per-face loops in parallel with rayon.
//!
//! ```no_run
//! use medsurf::compare;
//! use std::collections::BTreeMap;
//! let mut mesh = medsurf::mesh::shapes::icosphere(3, 1.0);
//! let mut overrides = BTreeMap::new();
//! overrides.insert("iterations".to_string(), 5.0);
//! compare::run("taubin", &mut mesh, &overrides).unwrap();
//! ```
//!
//! Lengths that are given "in mean edge lengths" are multiplied by the mean edge length of the
//! input mesh ([`crate::mesh::geometry::mean_edge_length`]), as the thesis' tables do (`||e||`).

pub mod adaptive;
pub mod bench;
pub mod bilateral_normal;
mod common;
pub mod fleishman;
pub mod guided;
pub mod hc_laplacian;
pub mod jones;
pub mod l0;
pub mod laplacian;
pub mod sun;
pub mod taubin;
pub mod windowed_sinc;

use crate::mesh::TriMesh;
use std::collections::BTreeMap;

/// Errors of the comparison suite. Each names the method, parameter or value at fault.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("unknown method `{name}`; valid methods are: {valid}")]
    UnknownMethod { name: String, valid: String },
    #[error("method `{method}` has no parameter `{key}`; its parameters are: {valid}")]
    UnknownParam {
        method: String,
        key: String,
        valid: String,
    },
    #[error("parameter `{key}` of method `{method}` is {value}, but it must be {expected}")]
    BadParam {
        method: String,
        key: String,
        value: f64,
        expected: String,
    },
    #[error("cannot read parameter `{text}`: {reason} (expected key=value, e.g. iterations=10)")]
    ParseParam { text: String, reason: String },
    #[error("method `{method}` needs a mesh with at least one face and one vertex")]
    EmptyMesh { method: String },
    #[error("method `{method}` failed: {message}")]
    Failed { method: String, message: String },
}

/// Kind of value a parameter takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// A real number.
    Real,
    /// A whole number (iteration counts); given as a number without fractional part.
    Count,
}

/// One documented parameter of a method.
#[derive(Debug, Clone, Copy)]
pub struct ParamSpec {
    /// Key used by `--param key=value` and the YAML `--params` file.
    pub name: &'static str,
    /// Default value; `None` means "computed from the mesh", as `help` says.
    pub default: Option<f64>,
    /// Smallest allowed value (inclusive).
    pub min: f64,
    /// Largest allowed value (inclusive).
    pub max: f64,
    pub kind: ParamKind,
    /// What it controls, its unit and where its default comes from.
    pub help: &'static str,
}

impl ParamSpec {
    const fn real(
        name: &'static str,
        default: f64,
        min: f64,
        max: f64,
        help: &'static str,
    ) -> Self {
        ParamSpec {
            name,
            default: Some(default),
            min,
            max,
            kind: ParamKind::Real,
            help,
        }
    }
    const fn auto(name: &'static str, min: f64, max: f64, help: &'static str) -> Self {
        ParamSpec {
            name,
            default: None,
            min,
            max,
            kind: ParamKind::Real,
            help,
        }
    }
    const fn count(name: &'static str, default: usize, max: usize, help: &'static str) -> Self {
        ParamSpec {
            name,
            default: Some(default as f64),
            min: 0.0,
            max: max as f64,
            kind: ParamKind::Count,
            help,
        }
    }
}

/// The resolved parameter values of one run: the defaults, overridden by the user's values.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    values: Vec<(&'static str, Option<f64>)>,
}

impl Params {
    /// Value of a declared parameter (`None` if it defaults to "computed from the mesh").
    pub fn opt(&self, name: &str) -> Option<f64> {
        self.values
            .iter()
            .find(|(n, _)| *n == name)
            .and_then(|(_, v)| *v)
    }
    /// Value of a declared parameter with a fixed default.
    pub fn get(&self, name: &str) -> f64 {
        self.opt(name).unwrap_or(f64::NAN)
    }
    /// Value of a declared count parameter.
    pub fn count(&self, name: &str) -> usize {
        self.get(name) as usize
    }
    /// `(name, value)` pairs in declaration order (`None`: computed from the mesh).
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, Option<f64>)> + '_ {
        self.values.iter().copied()
    }
}

/// A mesh denoising method: the common interface of the peers and of `adaptive`.
pub trait Method: Send + Sync {
    /// Registry name, e.g. `"bilateral-normal"`.
    fn name(&self) -> &'static str;
    /// One line: what it is and the paper it implements.
    fn summary(&self) -> &'static str;
    /// Its parameters, with defaults.
    fn params(&self) -> &'static [ParamSpec];
    /// Denoises `mesh` in place (vertex positions only; faces unchanged).
    fn run(&self, mesh: &mut TriMesh, params: &Params) -> Result<(), CompareError>;
}

static METHODS: &[&dyn Method] = &[
    &laplacian::Laplacian,
    &taubin::Taubin,
    &windowed_sinc::WindowedSinc,
    &hc_laplacian::HcLaplacian,
    &fleishman::Fleishman,
    &jones::Jones,
    &sun::Sun,
    &bilateral_normal::BilateralNormal,
    &guided::Guided,
    &l0::L0,
    &adaptive::Adaptive,
];

/// All registered methods, in table order.
pub fn methods() -> &'static [&'static dyn Method] {
    METHODS
}

/// Names of all registered methods, in table order.
pub fn method_names() -> Vec<&'static str> {
    METHODS.iter().map(|m| m.name()).collect()
}

/// The method called `name`, or [`CompareError::UnknownMethod`] listing the valid names.
pub fn find(name: &str) -> Result<&'static dyn Method, CompareError> {
    METHODS
        .iter()
        .copied()
        .find(|m| m.name() == name)
        .ok_or_else(|| CompareError::UnknownMethod {
            name: name.to_string(),
            valid: method_names().join(", "),
        })
}

/// Defaults of `method`, overridden by `overrides`; checks names, ranges and whole numbers.
pub fn resolve(
    method: &dyn Method,
    overrides: &BTreeMap<String, f64>,
) -> Result<Params, CompareError> {
    let specs = method.params();
    for key in overrides.keys() {
        if !specs.iter().any(|s| s.name == key) {
            return Err(CompareError::UnknownParam {
                method: method.name().to_string(),
                key: key.clone(),
                valid: specs.iter().map(|s| s.name).collect::<Vec<_>>().join(", "),
            });
        }
    }
    let mut values = Vec::with_capacity(specs.len());
    for s in specs {
        let v = overrides.get(s.name).copied().or(s.default);
        if let Some(x) = v {
            let bad = |expected: String| CompareError::BadParam {
                method: method.name().to_string(),
                key: s.name.to_string(),
                value: x,
                expected,
            };
            if !x.is_finite() || x < s.min || x > s.max {
                return Err(bad(format!("a number in [{}, {}]", s.min, s.max)));
            }
            if s.kind == ParamKind::Count && x.fract() != 0.0 {
                return Err(bad("a whole number".to_string()));
            }
        }
        values.push((s.name, v));
    }
    Ok(Params { values })
}

/// Parses `key=value` strings (the CLI's `--param`) into an override map.
pub fn parse_overrides(items: &[String]) -> Result<BTreeMap<String, f64>, CompareError> {
    let mut out = BTreeMap::new();
    for text in items {
        let err = |reason: &str| CompareError::ParseParam {
            text: text.clone(),
            reason: reason.to_string(),
        };
        let (k, v) = text.split_once('=').ok_or_else(|| err("no `=`"))?;
        let k = k.trim();
        if k.is_empty() {
            return Err(err("empty key"));
        }
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| err(&format!("`{}` is not a number", v.trim())))?;
        if out.insert(k.to_string(), x).is_some() {
            return Err(err("key given twice"));
        }
    }
    Ok(out)
}

/// Runs the method called `name` on `mesh` with `overrides` on its defaults.
pub fn run(
    name: &str,
    mesh: &mut TriMesh,
    overrides: &BTreeMap<String, f64>,
) -> Result<Params, CompareError> {
    let m = find(name)?;
    let p = resolve(m, overrides)?;
    m.run(mesh, &p)?;
    Ok(p)
}
