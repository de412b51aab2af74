"""The Python package against the `medsurf` command on the bundled samples, and its errors."""

from __future__ import annotations

import ast
import inspect
import json
import re
import threading
import time
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import medsurf
from conftest import REPO, read_ply, signed_volume

SAMPLES = REPO / "samples"
FORMATS = REPO / "tests" / "data" / "formats"

# (sample, CLI flags, the same as keyword arguments)
EXTRACTIONS = [
    ("us_phantom.nii.gz", ["--lower", "50"], {"lower": 50.0}),
    (
        "us_phantom.nii.gz",
        ["--lower", "50", "--surface", "scalar", "--largest-component", "--fill-holes"],
        {"lower": 50.0, "surface": "scalar", "largest_component": True, "fill_holes": True},
    ),
    (
        "SpinePhantomFreehandReconstructed.mha",
        ["--lower", "128", "--largest-component", "--fill-holes", "--space", "lps"],
        {"lower": 128.0, "largest_component": True, "fill_holes": True, "space": "lps"},
    ),
    ("mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz", ["--otsu"], {"otsu": True}),
    (
        "us_phantom.nii.gz",
        ["--lower", "50", "--surface", "scalar", "--upsample", "2,1,3"],
        {"lower": 50.0, "surface": "scalar", "upsample": (2, 1, 3)},
    ),
]


@pytest.mark.parametrize(
    "path",
    [
        SAMPLES / "us_phantom.nii.gz",
        SAMPLES / "SpinePhantomFreehandReconstructed.mha",
        FORMATS / "sphere_ascii.nrrd",
        FORMATS / "sphere_oblique.nii.gz",
        FORMATS / "dicom" / "s12",
    ],
    ids=lambda p: p.name,
)
def test_load_volume_matches_cli_info(cli, path):
    info = cli.json("info", "--json", path)
    vol = medsurf.load_volume(path)
    assert vol.format == info["format"]
    assert vol.data.shape == tuple(info["dims"])
    assert vol.data.dtype == np.float32 and vol.affine.dtype == np.float64
    np.testing.assert_array_equal(vol.affine, np.array(info["affine"]))
    assert vol.data.min() == np.float32(info["intensity_min"])
    assert vol.data.max() == np.float32(info["intensity_max"])
    assert vol.warnings == info["warnings"]
    assert list(vol.header["dims"][:3]) == info["dims"]


def test_load_volume_indexes_i_j_k():
    # The affine maps index (i, j, k) to the world: its voxel centre is where data[i, j, k] is.
    vol = medsurf.load_volume(SAMPLES / "us_phantom.nii.gz")
    assert vol.data.flags.f_contiguous
    nx, ny, nz = vol.data.shape
    assert (nx, ny, nz) == (64, 64, 20)
    # The phantom's ellipsoid is centred at the world origin: the brightest half of the voxels
    # has its centroid there, in world coordinates, only with (i, j, k) indexing.
    ijk = np.argwhere(vol.data > 50)
    world = ijk @ vol.affine[:3, :3].T + vol.affine[:3, 3]
    np.testing.assert_allclose(world.mean(axis=0), 0.0, atol=0.3)


@pytest.mark.parametrize("sample,flags,kwargs", EXTRACTIONS, ids=lambda x: str(x)[:40])
def test_extract_equals_the_cli(cli, tmp_path, sample, flags, kwargs):
    out, report = tmp_path / "cli.ply", tmp_path / "cli.json"
    cli("extract", SAMPLES / sample, "-o", out, "--report", report, *flags)
    expected = json.loads(report.read_text())
    cli_vertices, cli_faces = read_ply(out)

    vol = medsurf.load_volume(SAMPLES / sample)
    vertices, faces = medsurf.extract(vol.data, vol.affine, **kwargs)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    assert faces.shape == (expected["faces"], 3)
    assert vertices.shape == (expected["vertices"], 3)
    np.testing.assert_array_equal(vertices, cli_vertices)
    np.testing.assert_array_equal(faces, cli_faces)
    assert signed_volume(vertices, faces) == pytest.approx(expected["mesh_volume_mm3"], rel=1e-9)


def test_memory_order_and_dtype_do_not_change_the_surface():
    vol = medsurf.load_volume(SAMPLES / "us_phantom.nii.gz")
    reference = medsurf.extract(vol.data, vol.affine, lower=50)
    variants = {
        "C order": np.ascontiguousarray(vol.data),
        "strided view": np.repeat(vol.data, 2, axis=1)[:, ::2, :],
        "float64": vol.data.astype(np.float64),
        "nested lists": vol.data.tolist(),
    }
    for name, data in variants.items():
        vertices, faces = medsurf.extract(data, vol.affine.tolist(), lower=50)
        np.testing.assert_array_equal(vertices, reference[0], err_msg=name)
        np.testing.assert_array_equal(faces, reference[1], err_msg=name)
    # A label map of integers: the label's surface.
    labels = (vol.data > 50).astype(np.uint8) * 3
    vertices, faces = medsurf.extract(labels, vol.affine, label=3)
    mask_v, mask_f = medsurf.extract(vol.data, vol.affine, lower=50)
    np.testing.assert_array_equal(vertices, mask_v)
    np.testing.assert_array_equal(faces, mask_f)


def test_denoise_equals_the_cli(cli, tmp_path):
    mesh, out, report = tmp_path / "mc.ply", tmp_path / "cli.ply", tmp_path / "cli.json"
    cli("extract", SAMPLES / "us_phantom.nii.gz", "-o", mesh, "--lower", "50")
    cli("denoise", mesh, "-o", out, "--report", report,
        "--preset", "staircase", "--external-iterations", "2", "--param", "sigma_s=0.4")
    expected = json.loads(report.read_text())
    vertices, faces = read_ply(mesh)

    denoised, rep = medsurf.denoise(
        vertices, faces, "staircase", external_iterations=2, sigma_s=0.4, threads=1
    )
    np.testing.assert_array_equal(denoised, read_ply(out)[0])
    assert denoised.shape == vertices.shape and not np.array_equal(denoised, vertices)
    assert rep["n_faces"] == expected["n_faces"] == len(faces)
    assert rep["params"] == expected["params"]
    assert rep["params"]["external_iterations"] == 2
    assert rep["qp"]["count"] == expected["qp"]["count"]
    # The staircase pass keeps the volume (local volume preservation).
    v0, v1 = signed_volume(vertices, faces), signed_volume(denoised, faces)
    assert abs(v1 - v0) < 0.01 * v0


def test_denoise_defaults_to_auto_as_the_cli(cli, tmp_path):
    mesh, out, report = tmp_path / "mc.ply", tmp_path / "cli.ply", tmp_path / "cli.json"
    cli("extract", SAMPLES / "us_phantom.nii.gz", "-o", mesh, "--lower", "50")
    cli("denoise", mesh, "-o", out, "--report", report, "--external-iterations", "1")
    expected = json.loads(report.read_text())
    vertices, faces = read_ply(mesh)

    denoised, rep = medsurf.denoise(vertices, faces, external_iterations=1)
    np.testing.assert_array_equal(denoised, read_ply(out)[0])
    # (fixed-size arrays of the report, such as `risks`, come to Python as tuples)
    assert json.loads(json.dumps(rep["auto"])) == expected["auto"]
    assert rep["auto"]["noise_sigma"] > 0
    assert rep["params"] == expected["params"]


def test_run_equals_the_cli(cli, tmp_path):
    pipeline = REPO / "pipelines" / "ultrasound.yaml"
    sets = {"render.output": str(tmp_path / "sheet.png"), "noise.external_iterations": 1}
    cli("run", pipeline, "-o", tmp_path / "cli.ply", "--report", tmp_path / "cli.json",
        *[a for k, v in sets.items() for a in ("--set", f"{k}={v}")])
    expected = json.loads((tmp_path / "cli.json").read_text())

    report = medsurf.run(pipeline, output=tmp_path / "py.ply", set=sets,
                         report=tmp_path / "py.json")
    assert report["status"] == "ok" and report["exit_code"] == 0
    assert report["output"] == str(tmp_path / "py.ply")
    assert (tmp_path / "py.ply").read_bytes() == (tmp_path / "cli.ply").read_bytes()
    assert json.loads((tmp_path / "py.json").read_text())["params_sha256"] == (
        report["params_sha256"]
    )
    assert report["params_sha256"] == expected["params_sha256"]
    assert len(report["stages"]) == len(expected["stages"]) == 8
    for mine, theirs in zip(report["stages"], expected["stages"]):
        assert mine["name"] == theirs["name"]
        for key in ("faces", "vertices", "volume_mm3", "watertight"):
            assert mine.get(key) == theirs.get(key), (mine["name"], key)
    vertices, faces = read_ply(tmp_path / "py.ply")
    assert signed_volume(vertices, faces) == pytest.approx(
        next(s for s in report["stages"] if s["name"] == "noise")["volume_mm3"], rel=1e-9
    )
    # The list form of `set` is the same override.
    again = medsurf.run(pipeline, output=tmp_path / "py2.ply",
                        set=[f"{k}={v}" for k, v in sets.items()], threads=1)
    assert again["params_sha256"] == report["params_sha256"]
    assert (tmp_path / "py2.ply").read_bytes() == (tmp_path / "py.ply").read_bytes()


def test_failed_run_raises_with_the_report(tmp_path):
    pipeline = REPO / "pipelines" / "ultrasound.yaml"
    with pytest.raises(medsurf.MedsurfError, match="segmentation is empty") as info:
        medsurf.run(pipeline, output=tmp_path / "x.ply", set={"threshold.lower": 1e6})
    assert info.value.report["status"] == "failed"
    assert info.value.report["exit_code"] == 1
    assert str(tmp_path / "x.report.json") in str(info.value)
    assert not (tmp_path / "x.ply").exists()


def test_bad_pipelines_name_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nstages:\n  - load: {}\n  - threshold: { lowr: 3 }\n")
    with pytest.raises(medsurf.MedsurfError, match=r"bad\.yaml.*line 4.*lowr") as info:
        medsurf.run(bad)
    assert not hasattr(info.value, "report")
    with pytest.raises(medsurf.MedsurfError, match="cannot read pipeline .*missing.yaml"):
        medsurf.run(tmp_path / "missing.yaml")
    with pytest.raises(medsurf.MedsurfError, match="--set threshold.nope"):
        medsurf.run(REPO / "pipelines" / "ultrasound.yaml", set=["threshold.nope=1"])
    with pytest.raises(TypeError):
        medsurf.run(REPO / "pipelines" / "ultrasound.yaml", set=42)


def test_unreadable_volumes_raise_medsurf_error_naming_the_file(tmp_path):
    missing = tmp_path / "missing.nii.gz"
    with pytest.raises(medsurf.MedsurfError, match=re.escape(f"cannot read {missing}")):
        medsurf.load_volume(missing)
    junk = tmp_path / "junk.nii"
    junk.write_bytes(b"\x5c\x01\x00\x00" + bytes(100))
    with pytest.raises(medsurf.MedsurfError, match=re.escape(str(junk))):
        medsurf.load_volume(junk)
    for bad in ("bad_sizes.mhd", "bad_sizes.nhdr", "bad_direction.mha", "bad_bzip2.nrrd"):
        with pytest.raises(medsurf.MedsurfError, match=re.escape(str(FORMATS / bad))):
            medsurf.load_volume(FORMATS / bad)
    with pytest.raises(medsurf.MedsurfError, match="series"):
        medsurf.load_volume(SAMPLES / "us_phantom.nii.gz", series="1.2.3")
    with pytest.raises(ValueError, match="xform"):
        medsurf.load_volume(SAMPLES / "us_phantom.nii.gz", xform="best")


def test_extract_warns_when_the_largest_component_is_a_minority():
    # Four beads of 64 voxels: the largest component keeps one and drops three quarters.
    data = np.zeros((16, 16, 48), np.float32)
    for z0 in (2, 13, 24, 35):
        data[4:8, 4:8, z0 : z0 + 4] = 100
    match = r"kept 64 voxels and 192 were discarded.*largest_component=False"
    with pytest.warns(UserWarning, match=match):
        v, f = medsurf.extract(data, np.eye(4), lower=50, largest_component=True)
    whole = medsurf.extract(data, np.eye(4), lower=50)
    assert signed_volume(v, f) == pytest.approx(signed_volume(*whole) / 4, rel=1e-9)
    # One bead larger than the other three together: no warning.
    data[4:12, 4:12, 2:10] = 100
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        medsurf.extract(data, np.eye(4), lower=50, largest_component=True)


def test_extract_warns_when_hole_filling_fills_a_shell():
    # A hollow cube with a wall of 2 voxels: its cavity (12^3) is 73 % of the wall.
    data = np.zeros((24, 24, 24), np.float32)
    data[4:20, 4:20, 4:20] = 100
    data[6:18, 6:18, 6:18] = 0
    with pytest.warns(UserWarning, match=r"added 1728 voxels.*may be a shell.*fill_holes=False"):
        solid = medsurf.extract(data, np.eye(4), lower=50, fill_holes=True)
    shell = medsurf.extract(data, np.eye(4), lower=50)
    assert signed_volume(*solid) > signed_volume(*shell) + 1000
    # A wall of 4 voxels (a cavity of 14 %): no warning.
    data[6:18, 6:18, 6:18] = 100
    data[8:16, 8:16, 8:16] = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        medsurf.extract(data, np.eye(4), lower=50, fill_holes=True)


def test_bad_extract_input_raises():
    vol = medsurf.load_volume(SAMPLES / "us_phantom.nii.gz")
    data, affine = vol.data, vol.affine
    for bad in ["cubic", (1, 3), (0, 1, 1)]:
        with pytest.raises(ValueError, match="upsample must be"):
            medsurf.extract(data, affine, lower=50, upsample=bad)
    with pytest.raises(medsurf.MedsurfError, match="not interpolated"):
        medsurf.extract((data > 50).astype(np.uint8), affine, label=1, upsample="auto")
    with pytest.raises(ValueError, match=r"3D array.*\(64, 64\)"):
        medsurf.extract(data[:, :, 0], affine, lower=50)
    with pytest.raises(ValueError, match=r"affine must have shape \(4, 4\)"):
        medsurf.extract(data, affine[:3], lower=50)
    with pytest.raises(ValueError, match="last row"):
        medsurf.extract(data, affine * 2, lower=50)
    with pytest.raises(medsurf.MedsurfError, match="singular"):
        medsurf.extract(data, np.diag([1.0, 0.0, 1.0, 1.0]), lower=50)
    with pytest.raises(medsurf.MedsurfError, match="exactly one of"):
        medsurf.extract(data, affine)
    with pytest.raises(medsurf.MedsurfError, match="exactly one of"):
        medsurf.extract(data, affine, lower=50, label=1)
    with pytest.raises(medsurf.MedsurfError, match="`upper` needs `lower`"):
        medsurf.extract(data, affine, upper=50)
    with pytest.raises(medsurf.MedsurfError, match="range from 0 to 149.9"):
        medsurf.extract(data, affine, lower=1000)
    with pytest.raises(medsurf.MedsurfError, match="label map has no intensity"):
        medsurf.extract(data, affine, label=1, surface="scalar")
    with pytest.raises(medsurf.MedsurfError, match="Otsu"):
        medsurf.extract(np.zeros((4, 4, 4)), affine, otsu=True)
    with pytest.raises(ValueError, match="surface"):
        medsurf.extract(data, affine, lower=50, surface="smooth")
    with pytest.raises(ValueError, match="space"):
        medsurf.extract(data, affine, lower=50, space="ijk")
    with pytest.raises(ValueError):
        medsurf.extract([[[1, 2], [3]]], affine, lower=50)


def test_bad_denoise_input_raises():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(medsurf.MedsurfError, match="unknown preset|preset"):
        medsurf.denoise(vertices, faces, "smooth")
    with pytest.raises(medsurf.MedsurfError, match="unknown field `alpah`"):
        medsurf.denoise(vertices, faces, alpah=1.0)
    with pytest.raises(medsurf.MedsurfError, match="`external_iterations`: .*negative"):
        medsurf.denoise(vertices, faces, external_iterations=-1)
    with pytest.raises(medsurf.MedsurfError, match="refers to vertex 7"):
        medsurf.denoise(vertices, np.array([[0, 1, 7]]))
    with pytest.raises(medsurf.MedsurfError, match="refers to vertex -1"):
        medsurf.denoise(vertices, np.array([[0, 1, -1]]))
    with pytest.raises(TypeError, match="integer"):
        medsurf.denoise(vertices, faces.astype(np.float64))
    with pytest.raises(ValueError, match=r"vertices must have shape \(n, 3\)"):
        medsurf.denoise(vertices[:, :2], faces)
    with pytest.raises(ValueError, match=r"faces must have shape \(n, 3\)"):
        medsurf.denoise(vertices, faces.ravel())
    with pytest.raises(ValueError, match="threads"):
        medsurf.denoise(vertices, faces, threads=0)
    with pytest.raises(medsurf.MedsurfError):
        medsurf.denoise(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))


def test_the_gil_is_released_during_work():
    vol = medsurf.load_volume(SAMPLES / "us_phantom.nii.gz")
    vertices, faces = medsurf.extract(vol.data, vol.affine, lower=50)
    call = {}

    def work():
        call["start"] = time.perf_counter()
        medsurf.denoise(vertices, faces, "staircase", external_iterations=2, threads=1)
        call["end"] = time.perf_counter()

    thread = threading.Thread(target=work)
    ticks = []
    thread.start()
    while thread.is_alive():
        ticks.append(time.perf_counter())
    thread.join()
    start, end = call["start"], call["end"]
    assert end - start > 0.05, "the call is too short to tell"
    # Python ran in this thread all through the call: ticks in its middle half.
    middle = [t for t in ticks if start + 0.25 * (end - start) < t < end - 0.25 * (end - start)]
    assert len(middle) > 100, f"{len(middle)} ticks during a {end - start:.2f} s call"


def test_type_stubs_are_installed_and_match():
    package = resources.files("medsurf")
    assert package.joinpath("py.typed").is_file()
    stub = ast.parse(package.joinpath("_medsurf.pyi").read_text())
    stubbed = {f.name: f for f in stub.body if isinstance(f, ast.FunctionDef)}
    assert set(stubbed) == {"load_volume", "extract", "denoise", "run"}
    for name, node in stubbed.items():
        native = inspect.signature(getattr(medsurf, name))
        args = node.args
        names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
        if args.kwarg:
            names.append(args.kwarg.arg)
        assert names == list(native.parameters), name
        kinds = [p.kind for p in native.parameters.values()]
        assert kinds.count(inspect.Parameter.KEYWORD_ONLY) == len(args.kwonlyargs), name
    classes = {c.name for c in stub.body if isinstance(c, ast.ClassDef)}
    assert classes == {"MedsurfError", "LoadedVolume"}
    assert issubclass(medsurf.MedsurfError, Exception)
    assert medsurf.__version__ == medsurf._medsurf.__version__


def test_readme_example_runs(tmp_path, monkeypatch):
    """The README's Python example (nibabel in, trimesh out; neither is a dependency of
    medsurf, CI installs them for this test)."""
    nib = pytest.importorskip("nibabel")
    trimesh = pytest.importorskip("trimesh")
    readme = (REPO / "README.md").read_text()
    example = readme.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(example.strip().splitlines()) <= 12
    (tmp_path / "samples").mkdir()
    (tmp_path / "samples" / "us_phantom.nii.gz").write_bytes(
        (SAMPLES / "us_phantom.nii.gz").read_bytes()
    )
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(example, "README.md", "exec"), scope)
    written = trimesh.load(tmp_path / "us_phantom.ply", process=False)
    assert written.is_watertight
    img = nib.load(tmp_path / "samples" / "us_phantom.nii.gz")
    raw = medsurf.extract(img.get_fdata(), img.affine, lower=50, largest_component=True,
                          fill_holes=True)
    assert len(written.faces) == len(raw[1])
    assert written.volume == pytest.approx(signed_volume(*raw), rel=0.02)
