//! `medsurf._medsurf`: the Python bindings of the medsurf library (numpy in, numpy out).
//!
//! Thin on purpose: every function converts its arguments, releases the GIL, calls the library
//! as the CLI does, and converts the result back. Errors of the library raise `MedsurfError`
//! with the CLI's message (the cause chain on one line); arrays of the wrong shape raise
//! `ValueError`, of the wrong kind `TypeError`.

use medsurf::denoise::{DenoiseOverrides, Preset};
use medsurf::mesh::TriMesh;
use medsurf::pipeline::{Pipeline, RunOverrides};
use medsurf::surface::{McParams, Space, SurfaceKind};
use medsurf::volume::nifti::{LoadParams, XformChoice};
use medsurf::volume::threshold::ThresholdParams;
use medsurf::volume::{Upsample, Volume};
use nalgebra::{Matrix4, Point3};
use numpy::ndarray::{Array2, Array3, ShapeBuilder};
use numpy::{
    AllowTypeChange, IntoPyArray, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayLikeDyn,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyTypeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use std::path::PathBuf;

create_exception!(
    medsurf,
    MedsurfError,
    PyException,
    "An error of medsurf: unreadable or invalid input, invalid parameters, a failed run. The \
     message is the command-line tool's (it names the file, field or YAML line)."
);

/// The error's message followed by each cause whose text it does not already hold, as the CLI
/// prints it.
fn chain_message(err: &dyn std::error::Error) -> String {
    let mut message = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !message.contains(&text) {
            message = format!("{message}: {text}");
        }
        cause = c.source();
    }
    message
}

fn medsurf_err(err: impl std::error::Error) -> PyErr {
    MedsurfError::new_err(chain_message(&err))
}

/// A rayon pool of `threads` workers, or `None` for the global pool.
fn thread_pool(threads: Option<usize>) -> PyResult<Option<rayon::ThreadPool>> {
    match threads {
        None => Ok(None),
        Some(0) => Err(PyValueError::new_err("threads must be at least 1")),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(Some)
            .map_err(medsurf_err),
    }
}

fn in_pool<T: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> T + Send) -> T {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// Rejects a numpy array whose dtype is not an integer (before numpy would truncate floats).
fn require_integer_dtype(ob: &Bound<'_, PyAny>, what: &str) -> PyResult<()> {
    if let Ok(a) = ob.cast::<PyUntypedArray>() {
        let dtype = a.dtype();
        if !matches!(dtype.kind(), b'i' | b'u') {
            return Err(PyTypeError::new_err(format!(
                "{what} must be an integer array, got dtype {}",
                dtype.str()?
            )));
        }
    }
    Ok(())
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// An (n, 3) array as rows; any memory order.
fn rows3<T: Copy + numpy::Element>(
    a: &PyArrayLikeDyn<'_, T, AllowTypeChange>,
    what: &str,
) -> PyResult<Vec<[T; 3]>> {
    let view = a.as_array();
    if view.ndim() != 2 || view.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "{what} must have shape (n, 3), got {}",
            shape_text(view.shape())
        )));
    }
    Ok(view
        .rows()
        .into_iter()
        .map(|r| [r[0], r[1], r[2]])
        .collect())
}

/// A 4 x 4 voxel -> world affine with last row (0, 0, 0, 1).
fn affine4(a: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Matrix4<f64>> {
    let view = a.as_array();
    if view.shape() != [4, 4] {
        return Err(PyValueError::new_err(format!(
            "affine must have shape (4, 4), got {}",
            shape_text(view.shape())
        )));
    }
    let m = Matrix4::from_fn(|r, c| view[[r, c]]);
    if m.row(3)
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .any(|(a, b)| *a != b)
    {
        return Err(PyValueError::new_err(format!(
            "affine's last row must be [0, 0, 0, 1], got {:?}",
            m.row(3).iter().collect::<Vec<_>>()
        )));
    }
    Ok(m)
}

/// `(vertices (n, 3) float64, faces (m, 3) int64)`.
type MeshArrays<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>);

fn vertices_array<'py>(py: Python<'py>, positions: &[Point3<f64>]) -> Bound<'py, PyArray2<f64>> {
    let v: Vec<f64> = positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    Array2::from_shape_vec((positions.len(), 3), v)
        .expect("3 values per vertex")
        .into_pyarray(py)
}

fn mesh_arrays<'py>(py: Python<'py>, mesh: &TriMesh) -> MeshArrays<'py> {
    let f: Vec<i64> = mesh
        .faces()
        .iter()
        .flatten()
        .map(|&i| i64::from(i))
        .collect();
    (
        vertices_array(py, mesh.positions()),
        Array2::from_shape_vec((mesh.n_faces(), 3), f)
            .expect("3 values per face")
            .into_pyarray(py),
    )
}

/// A volume read from a file: `data` (numpy float32, indexed `[i, j, k]`, Fortran order, the
/// scaled intensities) and `affine` (4 x 4 float64, voxel indices -> world RAS millimetres).
#[pyclass(frozen, module = "medsurf")]
struct LoadedVolume {
    #[pyo3(get)]
    data: Py<PyArray3<f32>>,
    #[pyo3(get)]
    affine: Py<PyArray2<f64>>,
    /// `nifti1`, `nifti2`, `metaimage`, `nrrd` or `dicom`.
    #[pyo3(get)]
    format: &'static str,
    /// Which header fields gave the affine.
    #[pyo3(get)]
    affine_source: String,
    /// What the reader warned about (no orientation, non-finite voxels, ...).
    #[pyo3(get)]
    warnings: Vec<String>,
    /// The header summary (as `medsurf info --json` shows it).
    #[pyo3(get)]
    header: Py<PyAny>,
    dims: [usize; 3],
}

#[pymethods]
impl LoadedVolume {
    fn __repr__(&self) -> String {
        let [x, y, z] = self.dims;
        format!(
            "LoadedVolume(format='{}', shape=({x}, {y}, {z}), affine_source='{}')",
            self.format, self.affine_source
        )
    }
}

/// Reads a volume (NIfTI-1/2, MetaImage, NRRD, or a DICOM series: a folder or one file in it;
/// the format is detected from the content).
#[pyfunction]
#[pyo3(signature = (path, *, xform = "auto", frame = 0, series = None))]
fn load_volume(
    py: Python<'_>,
    path: PathBuf,
    xform: &str,
    frame: usize,
    series: Option<String>,
) -> PyResult<LoadedVolume> {
    let xform = match xform {
        "auto" => XformChoice::Auto,
        "sform" => XformChoice::Sform,
        "qform" => XformChoice::Qform,
        other => {
            return Err(PyValueError::new_err(format!(
                "xform must be \"auto\", \"sform\" or \"qform\", got {other:?}"
            )));
        }
    };
    let params = LoadParams {
        xform,
        frame,
        series,
    };
    let loaded = py
        .detach(|| medsurf::volume::read_volume(&path, &params))
        .map_err(medsurf_err)?;
    let dims = loaded.volume.dims();
    let m = *loaded.volume.voxel_to_world();
    let header = pythonize::pythonize(py, &loaded.header)?.unbind();
    let data = Array3::from_shape_vec((dims[0], dims[1], dims[2]).f(), loaded.volume.into_data())
        .expect("dims match the data")
        .into_pyarray(py)
        .unbind();
    let affine = Array2::from_shape_fn((4, 4), |(r, c)| m[(r, c)])
        .into_pyarray(py)
        .unbind();
    Ok(LoadedVolume {
        data,
        affine,
        format: loaded.format.as_str(),
        affine_source: loaded.affine_fields,
        warnings: loaded.warnings,
        header,
        dims,
    })
}

/// Segments a volume and extracts its closed, outward surface in world millimetres:
/// `(vertices (n, 3) float64, faces (m, 3) int64)`.
#[pyfunction]
#[pyo3(signature = (data, affine, *, lower = None, upper = None, label = None, otsu = false,
    largest_component = false, fill_holes = false, surface = "mask", space = "ras",
    upsample = None))]
#[allow(clippy::too_many_arguments)]
fn extract<'py>(
    py: Python<'py>,
    data: PyArrayLikeDyn<'py, f32, AllowTypeChange>,
    affine: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    lower: Option<f64>,
    upper: Option<f64>,
    label: Option<f64>,
    otsu: bool,
    largest_component: bool,
    fill_holes: bool,
    surface: &str,
    space: &str,
    upsample: Option<&Bound<'py, PyAny>>,
) -> PyResult<MeshArrays<'py>> {
    let upsample = upsample_arg(upsample)?;
    let surface = match surface {
        "mask" => SurfaceKind::Mask,
        "scalar" => SurfaceKind::Scalar,
        other => {
            return Err(PyValueError::new_err(format!(
                "surface must be \"mask\" or \"scalar\", got {other:?}"
            )));
        }
    };
    let space = match space {
        "ras" => Space::Ras,
        "lps" => Space::Lps,
        other => {
            return Err(PyValueError::new_err(format!(
                "space must be \"ras\" or \"lps\", got {other:?}"
            )));
        }
    };
    let m = affine4(&affine)?;
    let view = data.as_array();
    let dims: [usize; 3] = view.shape().try_into().map_err(|_| {
        PyValueError::new_err(format!(
            "data must be a 3D array indexed [i, j, k], got shape {}",
            shape_text(view.shape())
        ))
    })?;
    // x fastest, as the library stores voxels: the reversed axes iterate i fastest for any
    // memory order (a copy of a Fortran-ordered array is a straight read).
    let values: Vec<f32> = view.reversed_axes().iter().copied().collect();
    let volume = Volume::new(dims, values, m).map_err(medsurf_err)?;
    let tp = ThresholdParams {
        lower,
        upper,
        label,
        otsu,
        largest_component,
        fill_holes,
    };
    let ex = py
        .detach(|| {
            let mc = McParams {
                surface,
                space,
                upsample,
            };
            medsurf::surface::extract(&volume, &tp, &mc)
        })
        .map_err(medsurf_err)?;
    for w in ex
        .segmentation
        .warnings("`largest_component=False`", "`fill_holes=False`")
    {
        let text = std::ffi::CString::new(w).expect("the warning has no NUL byte");
        PyErr::warn(py, &py.get_type::<PyUserWarning>(), &text, 1)?;
    }
    Ok(mesh_arrays(py, &ex.mesh))
}

/// `extract`'s `upsample`: None or "none", "auto", or three factors.
fn upsample_arg(v: Option<&Bound<'_, PyAny>>) -> PyResult<Upsample> {
    let Some(v) = v.filter(|v| !v.is_none()) else {
        return Ok(Upsample::None);
    };
    let bad = || {
        PyValueError::new_err(format!(
            "upsample must be None, \"none\", \"auto\" or three factors such as (1, 1, 3), \
             got {v}"
        ))
    };
    if let Ok(s) = v.extract::<String>() {
        return match s.as_str() {
            "none" => Ok(Upsample::None),
            "auto" => Ok(Upsample::Auto),
            _ => Err(bad()),
        };
    }
    let f: Vec<usize> = v.extract().map_err(|_| bad())?;
    if f.len() != 3
        || f.iter()
            .any(|&x| x == 0 || x > medsurf::volume::resample::MAX_FACTOR)
    {
        return Err(bad());
    }
    Ok(Upsample::Factors([f[0], f[1], f[2]]))
}

/// Hurtado's adaptive-patch denoising of a triangle mesh: `(vertices, report)`; the faces are
/// unchanged.
#[pyfunction]
#[pyo3(signature = (vertices, faces, preset = "auto", *, threads = None, **params))]
fn denoise<'py>(
    py: Python<'py>,
    vertices: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    faces: &Bound<'py, PyAny>,
    preset: &str,
    threads: Option<usize>,
    params: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyAny>)> {
    require_integer_dtype(faces, "faces")?;
    let faces: PyArrayLikeDyn<'py, i64, AllowTypeChange> = faces.extract()?;
    let positions: Vec<Point3<f64>> = rows3(&vertices, "vertices")?
        .into_iter()
        .map(Point3::from)
        .collect();
    let n = positions.len();
    let mut face_list = Vec::new();
    for (f, row) in rows3(&faces, "faces")?.into_iter().enumerate() {
        let index = |i: i64| {
            u32::try_from(i).map_err(|_| {
                MedsurfError::new_err(format!(
                    "face {f} refers to vertex {i}, but the mesh has only {n} vertices"
                ))
            })
        };
        face_list.push([index(row[0])?, index(row[1])?, index(row[2])?]);
    }
    let mut mesh = TriMesh::new(positions, face_list).map_err(medsurf_err)?;
    let preset: Preset = preset.parse().map_err(medsurf_err)?;
    // `auto` measures the mesh first, as `medsurf denoise` does; the parameters given win.
    let (mut p, auto) = preset.params_for(&mesh);
    if let Some(d) = params {
        // One key at a time first, so that a bad value is named (serde's messages name an
        // unknown key but not the key of a value of the wrong type).
        for (key, value) in d.iter() {
            let one = PyDict::new(py);
            one.set_item(&key, value)?;
            pythonize::depythonize::<DenoiseOverrides>(one.as_any()).map_err(|e| {
                MedsurfError::new_err(format!(
                    "denoise parameter `{key}`: {e} (the keys are those of a pipeline's denoise \
                     stage; see `medsurf stages`)"
                ))
            })?;
        }
        let ov: DenoiseOverrides = pythonize::depythonize(d.as_any()).map_err(medsurf_err)?;
        ov.apply(&mut p);
    }
    p.validate().map_err(medsurf_err)?;
    let pool = thread_pool(threads)?;
    let mut report = py
        .detach(|| in_pool(pool.as_ref(), || medsurf::denoise::denoise(&mut mesh, &p)))
        .map_err(medsurf_err)?;
    report.auto = auto;
    let report = pythonize::pythonize(py, &report)?;
    Ok((vertices_array(py, mesh.positions()), report))
}

/// `STAGE.PARAM=VALUE` strings from a list of them or a mapping `{"STAGE.PARAM": value}`.
fn set_strings(set: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    let Some(set) = set else {
        return Ok(Vec::new());
    };
    if let Ok(d) = set.cast::<PyDict>() {
        let mut out = Vec::with_capacity(d.len());
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err("set: keys must be strings \"STAGE.PARAM\""))?;
            // YAML scalars: booleans in lower case, numbers and strings as Python prints them.
            let value = if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
                b.is_true().to_string()
            } else if v.is_none() {
                "null".to_string()
            } else if let Ok(s) = v.cast::<PyString>() {
                s.to_string()
            } else {
                v.str()?.to_string()
            };
            out.push(format!("{key}={value}"));
        }
        return Ok(out);
    }
    if set.is_instance_of::<PyString>() {
        return Ok(vec![set.extract()?]);
    }
    if let Ok(l) = set.cast::<PyList>() {
        return l.iter().map(|s| s.extract::<String>()).collect();
    }
    set.extract::<Vec<String>>().map_err(|_| {
        PyTypeError::new_err(
            "set must be a list of \"STAGE.PARAM=VALUE\" strings or a dict {\"STAGE.PARAM\": value}",
        )
    })
}

/// Runs a YAML pipeline (as `medsurf run`) and returns its report as a dict; the report file is
/// written too. A failed run raises `MedsurfError` whose `report` attribute holds the report.
#[pyfunction]
#[pyo3(signature = (pipeline_path, input = None, output = None, set = None, *, report = None,
    series = None, threads = None))]
#[allow(clippy::too_many_arguments)]
fn run<'py>(
    py: Python<'py>,
    pipeline_path: PathBuf,
    input: Option<PathBuf>,
    output: Option<PathBuf>,
    set: Option<&Bound<'py, PyAny>>,
    report: Option<PathBuf>,
    series: Option<String>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyAny>> {
    let ov = RunOverrides {
        input,
        output,
        report,
        sets: set_strings(set)?,
        series,
    };
    let pool = thread_pool(threads)?;
    let pipeline = py
        .detach(|| Pipeline::load(&pipeline_path, &ov))
        .map_err(medsurf_err)?;
    let (run_report, result) = py.detach(|| in_pool(pool.as_ref(), || pipeline.run_and_report()));
    let report_dict = pythonize::pythonize(py, &run_report)?;
    match result {
        Ok(()) => Ok(report_dict),
        Err(e) => {
            let err = MedsurfError::new_err(format!(
                "{} (report: {})",
                chain_message(&e),
                pipeline.report.display()
            ));
            err.value(py).setattr("report", report_dict)?;
            Err(err)
        }
    }
}

#[pymodule]
fn _medsurf(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MedsurfError", m.py().get_type::<MedsurfError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<LoadedVolume>()?;
    m.add_function(wrap_pyfunction!(load_volume, m)?)?;
    m.add_function(wrap_pyfunction!(extract, m)?)?;
    m.add_function(wrap_pyfunction!(denoise, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    Ok(())
}
