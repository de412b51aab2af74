//! End-to-end tests of the YAML pipelines (`medsurf run | validate | stages`) on phantoms made
//! in code, with analytic ground truth.

use crate::util::{Dir, assert_exit, medsurf, stderr, stdout};
use medsurf::mesh::{self, TriMesh, io::read_mesh};
use medsurf::pipeline::{Pipeline, RunOverrides};
use medsurf::volume::Volume;
use medsurf::volume::nifti_write::{WriteOptions, write_nifti};
use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
use nalgebra::Matrix4;
use std::path::Path;

/// A sphere phantom (radius about a third of the field of view) written as NIfTI.
fn write_sphere(
    path: &Path,
    dims: [usize; 3],
    spacing: [f64; 3],
) -> medsurf::volume::phantom::Phantom {
    let p = phantom(&PhantomParams {
        shape: PhantomShape::Sphere,
        dims,
        spacing,
        ..Default::default()
    })
    .unwrap();
    write_nifti(path, &p.volume, &WriteOptions::default()).unwrap();
    p
}

const BASIC: &str = "\
name: basic
input: vol.nii.gz
output: out/surface.ply
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: mask }
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - denoise: { name: noise, preset: noise, max_vars: 20, external_iterations: 1 }
  - volume_check: { reference: marching_cubes, tolerance: 0.02 }
  - write_ply: {}
";

fn ply_header(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(10).position(|w| w == b"end_header").unwrap();
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

fn report(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn end_to_end_on_a_phantom() {
    let dir = Dir::new("pipe-e2e");
    write_sphere(&dir.join("vol.nii.gz"), [32, 32, 32], [1.0, 1.0, 1.0]);
    std::fs::write(dir.join("p.yaml"), BASIC).unwrap();
    // Run from another directory: paths are relative to the pipeline file.
    let out = medsurf([
        "run",
        dir.join("p.yaml").to_str().unwrap(),
        "--threads",
        "2",
    ]);
    assert_exit(&out, 0);
    let ply = dir.join("out/surface.ply");
    let m = read_mesh(&ply).unwrap();
    let r = mesh::Topology::build(&m).validate(&m);
    assert!(r.is_watertight(), "{r:?}");
    assert!(mesh::signed_volume(&m) > 0.0);
    assert!(ply_header(&ply).contains("comment SPACE=RAS"));
    let rep = report(&dir.join("out/surface.report.json"));
    for key in [
        "medsurf_version",
        "pipeline",
        "params_sha256",
        "input",
        "affine",
        "affine_source",
        "voxel_volume_mm3",
        "stages",
        "volume_check",
    ] {
        assert!(rep.get(key).is_some(), "report lacks {key}: {rep}");
    }
    assert_eq!(rep["status"], "ok");
    assert_eq!(rep["volume_check"]["passed"], true);
    let stages = rep["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 7);
    assert_eq!(stages[2]["kind"], "marching_cubes");
    assert_eq!(stages[2]["self_intersections"], 0);
    let noise = &stages[4];
    assert_eq!(noise["name"], "noise");
    for key in [
        "volume_mm3",
        "area_mm2",
        "faces",
        "vertices",
        "watertight",
        "relative_volume_change",
        "distance_to_mc_mm",
        "self_intersections",
        "flipped_faces",
    ] {
        assert!(
            noise.get(key).is_some(),
            "denoise stage lacks {key}: {noise}"
        );
    }
    assert_eq!(noise["watertight"], true);
    assert_eq!(noise["self_intersections"], 0);
    let rel = rep["volume_check"]["relative_change"].as_f64().unwrap();
    assert!(rel.abs() < 0.02);
}

#[test]
fn validate_and_stages_commands() {
    let dir = Dir::new("pipe-validate");
    std::fs::write(dir.join("p.yaml"), BASIC).unwrap();
    let out = medsurf(["validate", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&out, 0);
    assert!(
        stdout(&out).contains("staircase -> noise"),
        "{}",
        stdout(&out)
    );
    let out = medsurf(["stages"]);
    assert_exit(&out, 0);
    let s = stdout(&out);
    for kind in [
        "load",
        "threshold",
        "marching_cubes",
        "denoise",
        "volume_check",
        "write_ply",
        "render",
    ] {
        assert!(s.contains(&format!("{kind}:")), "stages lacks {kind}");
    }
    assert!(
        s.contains("largest_component") && s.contains("restore_volume") && s.contains("tolerance")
    );
}

/// Runs `validate` on `yaml` and returns stderr, asserting exit code 2.
fn invalid(name: &str, yaml: &str, extra: &[&str]) -> String {
    let dir = Dir::new(name);
    std::fs::write(dir.join("p.yaml"), yaml).unwrap();
    let mut args = vec![
        "validate".to_string(),
        dir.join("p.yaml").display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let out = medsurf(&args);
    assert_exit(&out, 2);
    stderr(&out)
}

#[test]
fn bad_pipelines_name_the_line() {
    let e = invalid(
        "bad-key",
        &BASIC.replace("largest_component", "largest_componet"),
        &[],
    );
    assert!(
        e.contains("line 6") && e.contains("did you mean `largest_component`"),
        "{e}"
    );
    let e = invalid("bad-type", &BASIC.replace("lower: 50", "lower: fifty"), &[]);
    assert!(e.contains("line 6"), "{e}");
    let e = invalid("bad-kind", &BASIC.replace("- load: {}", "- lod: {}"), &[]);
    assert!(e.contains("line 5") && e.contains("lod"), "{e}");
    let e = invalid(
        "bad-order",
        &BASIC.replace("  - marching_cubes: { surface: mask }\n", ""),
        &[],
    );
    assert!(
        e.contains("cannot run here") && e.contains("marching_cubes"),
        "{e}"
    );
    let e = invalid(
        "bad-range",
        &BASIC.replace("tolerance: 0.02", "tolerance: -1"),
        &[],
    );
    assert!(e.contains("line 10") && e.contains("tolerance"), "{e}");
    let e = invalid(
        "bad-dup",
        &BASIC
            .replace("name: noise, ", "")
            .replace("name: staircase, ", ""),
        &[],
    );
    assert!(e.contains("denoise") && e.contains("name:"), "{e}");
    let e = invalid(
        "bad-vars",
        &BASIC.replace("max_vars: 20 }", "max_vars: 0 }"),
        &[],
    );
    assert!(e.contains("max_vars"), "{e}");
    let e = invalid("bad-set", BASIC, &["--set", "noize.delta=3"]);
    assert!(e.contains("did you mean `noise`"), "{e}");
    let e = invalid("bad-set2", BASIC, &["--set", "noise.delat=3"]);
    assert!(e.contains("did you mean `delta`"), "{e}");
    let e = invalid("bad-ext", BASIC, &["--set", "write_ply.path=surface.obj"]);
    assert!(e.contains("line 11") && e.contains(".ply"), "{e}");
    let e = invalid("no-write", &BASIC.replace("  - write_ply: {}\n", ""), &[]);
    assert!(e.contains("write_ply"), "{e}");
    let mc = "marching_cubes: { surface: mask }";
    let e = invalid(
        "bad-upsample",
        &BASIC.replace(mc, "marching_cubes: { surface: mask, upsample: [1, 3] }"),
        &[],
    );
    assert!(e.contains("line 7") && e.contains("three factors"), "{e}");
    let e = invalid(
        "bad-upsample2",
        BASIC,
        &["--set", "marching_cubes.upsample=cubic"],
    );
    assert!(e.contains("`none`, `auto`"), "{e}");
    let labels = BASIC
        .replace(
            "lower: 50, largest_component: true, fill_holes: true",
            "labels: all",
        )
        .replace(mc, "marching_cubes: { upsample: auto }")
        .replace("out/surface.ply", "out/label_{label}.ply");
    let e = invalid("label-upsample", &labels, &[]);
    assert!(
        e.contains("line 7") && e.contains("not interpolated"),
        "{e}"
    );
}

#[test]
fn set_overrides_reach_the_stages() {
    let file = Path::new("/nonexistent/p.yaml");
    let ov = RunOverrides {
        sets: vec![
            "threshold.lower=0.5".into(),
            "noise.delta=10".into(),
            "noise.restore_volume=true".into(),
        ],
        ..Default::default()
    };
    let p = Pipeline::from_str(BASIC, file, &ov).unwrap();
    let plain = Pipeline::from_str(BASIC, file, &RunOverrides::default()).unwrap();
    assert_ne!(p.params_hash(), plain.params_hash());
    let json = serde_json::to_value(&p.spec.stages).unwrap();
    assert_eq!(json[1]["threshold"]["lower"], 0.5);
    assert_eq!(json[4]["denoise"]["delta"], 10.0);
    assert_eq!(json[4]["denoise"]["restore_volume"], true);
    // Relative paths are resolved against the pipeline file's folder.
    assert_eq!(p.input, Path::new("/nonexistent/vol.nii.gz"));
    assert_eq!(p.output, Path::new("/nonexistent/out/surface.ply"));
    assert_eq!(p.report, Path::new("/nonexistent/out/surface.report.json"));
}

#[test]
fn empty_segmentation_fails_cleanly() {
    let dir = Dir::new("pipe-empty");
    write_sphere(&dir.join("vol.nii.gz"), [16, 16, 16], [1.0; 3]);
    std::fs::write(dir.join("p.yaml"), BASIC).unwrap();
    let out = medsurf([
        "run",
        dir.join("p.yaml").to_str().unwrap(),
        "--set",
        "threshold.lower=1000",
    ]);
    assert_exit(&out, 1);
    let e = stderr(&out);
    assert!(e.contains("empty") && e.contains("1000"), "{e}");
    assert!(!dir.join("out/surface.ply").exists());
    let rep = report(&dir.join("out/surface.report.json"));
    assert_eq!(rep["status"], "failed");
    assert!(rep["error"].as_str().unwrap().contains("intensities span"));
    // Nothing but the report is left in the output folder.
    assert_eq!(std::fs::read_dir(dir.join("out")).unwrap().count(), 1);
}

#[test]
fn failed_volume_check_exits_3_and_writes_nothing() {
    let dir = Dir::new("pipe-vcheck");
    write_sphere(&dir.join("vol.nii.gz"), [20, 20, 20], [1.0; 3]);
    let yaml = "\
name: strict
input: vol.nii.gz
output: out.ply
stages:
  - load: {}
  - threshold: { lower: 50 }
  - marching_cubes: {}
  - write_ply: {}
  - volume_check: { reference: voxels, tolerance: 0.00001 }
";
    std::fs::write(dir.join("p.yaml"), yaml).unwrap();
    let out = medsurf(["run", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&out, 3);
    assert!(!dir.join("out.ply").exists());
    let rep = report(&dir.join("out.report.json"));
    assert_eq!(rep["volume_check"]["passed"], false);
    assert_eq!(rep["exit_code"], 3);
    // The same with `warn` passes and writes.
    std::fs::write(
        dir.join("p.yaml"),
        yaml.replace("0.00001 }", "0.00001, on_violation: warn }"),
    )
    .unwrap();
    assert_exit(&medsurf(["run", dir.join("p.yaml").to_str().unwrap()]), 0);
    assert!(dir.join("out.ply").exists());
    assert!(dir.listing().iter().all(|f| !f.contains("staged")));
}

/// The same mask stored RAS and stored LAS (mirrored i axis, det < 0) gives the same positive
/// volume and the same world bounding box.
#[test]
fn mirrored_affine_gives_the_same_surface() {
    let dir = Dir::new("pipe-mirror");
    let p = write_sphere(&dir.join("ras.nii.gz"), [24, 20, 16], [1.0, 1.5, 2.0]);
    let v = &p.volume;
    let [nx, ny, nz] = v.dims();
    let mut flipped = Vec::with_capacity(v.len());
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                flipped.push(*v.get(nx - 1 - i, j, k));
            }
        }
    }
    // World of voxel i' = world of voxel nx-1-i: x' = A (nx-1-i', j, k).
    let mut flip = Matrix4::identity();
    flip[(0, 0)] = -1.0;
    flip[(0, 3)] = (nx - 1) as f64;
    let las = Volume::new(v.dims(), flipped, v.voxel_to_world() * flip).unwrap();
    write_nifti(&dir.join("las.nii.gz"), &las, &WriteOptions::default()).unwrap();
    let yaml = "\
name: mirror
input: ras.nii.gz
output: ras.ply
stages:
  - load: {}
  - threshold: { lower: 50 }
  - marching_cubes: { surface: mask }
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - write_ply: {}
";
    std::fs::write(dir.join("p.yaml"), yaml).unwrap();
    let run = |input: &str, output: &str| -> TriMesh {
        let out = medsurf([
            "run",
            dir.join("p.yaml").to_str().unwrap(),
            "--input",
            dir.join(input).to_str().unwrap(),
            "--output",
            dir.join(output).to_str().unwrap(),
        ]);
        assert_exit(&out, 0);
        read_mesh(dir.join(output)).unwrap()
    };
    let (a, b) = (run("ras.nii.gz", "a.ply"), run("las.nii.gz", "b.ply"));
    let (va, vb) = (mesh::signed_volume(&a), mesh::signed_volume(&b));
    assert!(va > 0.0 && vb > 0.0);
    assert!((va / vb - 1.0).abs() < 1e-4, "{va} vs {vb}");
    let (ba, bb) = (
        mesh::bounding_box(&a).unwrap(),
        mesh::bounding_box(&b).unwrap(),
    );
    // The marching-cubes surfaces are identical; after smoothing, round-off differs with the
    // vertex order (ring sums), and a fold-guard decision at its threshold may follow it: a few
    // hundredths of a voxel.
    assert!(
        (ba.0 - bb.0).norm() < 0.05 && (ba.1 - bb.1).norm() < 0.05,
        "{ba:?} vs {bb:?}"
    );
}

/// The start of the recipes on the ultrasound-like phantoms below.
const US_RECIPE_HEAD: &str = "\
name: us
input: us.nii.gz
output: us.ply
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
";

/// The thesis' two-pass recipe on an ultrasound-like phantom (thick slices, speckle) brings the
/// surface closer to the analytic truth than raw marching cubes.
#[test]
fn two_passes_approach_the_truth() {
    let dir = Dir::new("pipe-truth");
    let ph = phantom(&PhantomParams {
        shape: PhantomShape::Ellipsoid,
        dims: [64, 64, 20],
        spacing: [0.5, 0.5, 2.0],
        speckle: 0.2,
        blur: 0.5,
        seed: 3,
    })
    .unwrap();
    let input = dir.join("us.nii.gz");
    write_nifti(&input, &ph.volume, &WriteOptions::default()).unwrap();
    let yaml = [
        US_RECIPE_HEAD,
        "  - marching_cubes: { surface: mask }
  - write_ply: { name: raw, path: raw.ply }
  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: noise }
  - write_ply: {}
",
    ]
    .concat();
    let p = Pipeline::from_str(&yaml, &dir.join("p.yaml"), &RunOverrides::default()).unwrap();
    let (_, result) = p.run();
    result.unwrap();
    let raw = read_mesh(dir.join("raw.ply")).unwrap();
    let smooth = read_mesh(dir.join("us.ply")).unwrap();
    let m_raw = medsurf::metrics::compare(&raw, &ph.truth).unwrap();
    let m_smooth = medsurf::metrics::compare(&smooth, &ph.truth).unwrap();
    assert!(
        m_smooth.mean_vertex_distance < m_raw.mean_vertex_distance,
        "distance {} -> {}",
        m_raw.mean_vertex_distance,
        m_smooth.mean_vertex_distance
    );
    assert!(
        m_smooth.msae_deg < m_raw.msae_deg,
        "MSAE {} -> {}",
        m_raw.msae_deg,
        m_smooth.msae_deg
    );
}

/// Writes the phantom as `us.nii.gz` in `dir`, runs `yaml` on it and returns the phantom and the
/// run report.
fn run_on_phantom(
    dir: &Dir,
    yaml: &str,
    params: &PhantomParams,
) -> (medsurf::volume::phantom::Phantom, serde_json::Value) {
    let ph = phantom(params).unwrap();
    write_nifti(&dir.join("us.nii.gz"), &ph.volume, &WriteOptions::default()).unwrap();
    let p = Pipeline::from_str(yaml, &dir.join("p.yaml"), &RunOverrides::default()).unwrap();
    let (report, result) = p.run();
    result.unwrap();
    (ph, serde_json::to_value(&report).unwrap())
}

/// `auto`'s noise pass runs one external iteration on what the staircase pass leaves of a clean
/// image, two on a speckled one: the report records the marching-cubes surface's noise
/// estimate it decided from.
#[test]
fn auto_noise_pass_counts_iterations_from_the_image_noise() {
    let dir = Dir::new("pipe-source-noise");
    let yaml = [
        US_RECIPE_HEAD,
        "  - marching_cubes: { surface: scalar }
  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: auto }
  - write_ply: {}
",
    ]
    .concat();
    let mut seen = Vec::new();
    for speckle in [0.0, 0.5] {
        let params = PhantomParams {
            shape: PhantomShape::Ellipsoid,
            dims: [64, 64, 20],
            spacing: [0.5, 0.5, 2.0],
            speckle,
            blur: 0.75,
            seed: 3,
        };
        let (_, v) = run_on_phantom(&dir, &yaml, &params);
        let noise = v["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == "noise")
            .unwrap()
            .clone();
        let auto = &noise["denoise"]["auto"];
        let source = auto["source_noise_sigma"].as_f64().unwrap();
        let iterations = auto["external_iterations"].as_u64().unwrap();
        assert_eq!(
            noise["denoise"]["params"]["external_iterations"].as_u64(),
            Some(iterations)
        );
        // One light iteration on a clean image, the noise preset's two full ones otherwise.
        let steps = if iterations == 1 { 2 } else { 10 };
        assert_eq!(
            noise["denoise"]["params"]["vertex_update"]["iterations"].as_u64(),
            Some(steps)
        );
        assert_eq!(auto["vertex_iterations"].as_u64(), Some(steps));
        seen.push((speckle, source, iterations));
    }
    let clean_limit = medsurf::denoise::adapt::CLEAN_SOURCE_NOISE;
    assert!(seen[0].1 < clean_limit && seen[0].2 == 1, "{seen:?}");
    assert!(seen[1].1 > clean_limit && seen[1].2 == 2, "{seen:?}");
}

/// `upsample: auto` extracts a clean thick-slice image on a near-isotropic grid, which brings
/// the smoothed surface closer to the truth, and leaves a speckled one on its grid; the report
/// says which and why.
#[test]
fn upsampling_a_clean_thick_slice_image_approaches_the_truth() {
    let dir = Dir::new("pipe-upsample");
    let yaml = |up: &str| {
        [
            US_RECIPE_HEAD,
            &format!("  - marching_cubes: {{ surface: scalar, upsample: {up} }}\n"),
            "  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: auto }
  - write_ply: {}
",
        ]
        .concat()
    };
    let run = |up: &str, speckle: f64| {
        let params = PhantomParams {
            shape: PhantomShape::Torus,
            dims: [56, 56, 16],
            spacing: [1.0, 1.0, 3.0],
            speckle,
            blur: 0.5,
            seed: 5,
        };
        let (ph, v) = run_on_phantom(&dir, &yaml(up), &params);
        let mc = v["stages"][2].clone();
        // The staircase pass runs unless the surface came from an upsampled grid.
        let skipped = v["stages"][3]["skipped"].is_string();
        assert_eq!(
            skipped,
            mc["upsampled"]["applied"] == true,
            "{}",
            v["stages"][3]
        );
        let out = read_mesh(dir.join("us.ply")).unwrap();
        let m = medsurf::metrics::compare(&out, &ph.truth).unwrap();
        (mc, m.msae_deg, m.mean_vertex_distance)
    };
    let (mc_none, msae_none, dist_none) = run("none", 0.0);
    let (mc_up, msae_up, dist_up) = run("auto", 0.0);
    assert!(mc_none.get("upsampled").is_none(), "{mc_none}");
    let up = &mc_up["upsampled"];
    assert_eq!(up["applied"], true, "{up}");
    assert_eq!(up["factors"], serde_json::json!([1, 1, 3]));
    assert_eq!(up["upsampled_dims"], serde_json::json!([56, 56, 48]));
    assert!(
        up["source_noise_sigma"].as_f64().unwrap()
            < medsurf::surface::upsample::UPSAMPLE_MAX_SOURCE_NOISE
    );
    assert!(mc_up["faces"].as_u64() > mc_none["faces"].as_u64());
    eprintln!("MSAE {msae_none} -> {msae_up}, distance {dist_none} -> {dist_up}");
    assert!(msae_up < 0.6 * msae_none, "MSAE {msae_none} -> {msae_up}");
    assert!(
        dist_up < 0.8 * dist_none,
        "distance {dist_none} -> {dist_up}"
    );
    // Speckle: the test reads the noise and keeps the grid.
    let (mc_speckled, _, _) = run("auto", 0.5);
    let up = &mc_speckled["upsampled"];
    assert_eq!(up["applied"], false, "{up}");
    assert!(up["upsampled_dims"].is_null());
    assert!(
        up["source_noise_sigma"].as_f64().unwrap()
            >= medsurf::surface::upsample::UPSAMPLE_MAX_SOURCE_NOISE
    );
}

/// The whole pipeline gives the same bytes with 1 and 2 threads.
#[test]
fn pipeline_output_does_not_depend_on_threads() {
    let dir = Dir::new("pipe-threads");
    write_sphere(&dir.join("vol.nii.gz"), [24, 24, 24], [1.0, 1.0, 1.5]);
    // With an upsampled grid too (the interpolation runs in parallel).
    let yaml = BASIC.replace(
        "{ surface: mask }",
        "{ surface: scalar, upsample: [1, 2, 3] }",
    );
    std::fs::write(dir.join("p.yaml"), yaml).unwrap();
    let mut outputs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.join(&format!("t{threads}.ply"));
        let o = medsurf([
            "run",
            dir.join("p.yaml").to_str().unwrap(),
            "--threads",
            threads,
            "--output",
            out.to_str().unwrap(),
        ]);
        assert_exit(&o, 0);
        outputs.push(std::fs::read(&out).unwrap());
        let r = report(&dir.join(&format!("t{threads}.report.json")));
        assert_eq!(r["stages"][2]["upsampled"]["applied"], true);
    }
    assert!(outputs[0] == outputs[1], "1 and 2 threads differ");
}

/// `write_ply: { space: lps }` tags the file and negates x and y; the surface stays outward.
#[test]
fn lps_output_is_tagged_and_mirrored() {
    let dir = Dir::new("pipe-lps");
    write_sphere(&dir.join("vol.nii.gz"), [20, 24, 16], [1.0, 1.0, 2.0]);
    std::fs::write(dir.join("p.yaml"), BASIC).unwrap();
    let run = |name: &str, extra: &[&str]| -> TriMesh {
        let out = dir.join(name);
        let mut args = vec![
            "run".to_string(),
            dir.join("p.yaml").display().to_string(),
            "--output".into(),
            out.display().to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        assert_exit(&medsurf(&args), 0);
        read_mesh(&out).unwrap()
    };
    let ras = run("ras.ply", &[]);
    let lps = run("lps.ply", &["--set", "write_ply.space=lps"]);
    assert!(ply_header(&dir.join("lps.ply")).contains("comment SPACE=LPS"));
    for (a, b) in ras.positions().iter().zip(lps.positions()) {
        assert_eq!((a.x, a.y, a.z), (-b.x, -b.y, b.z));
    }
    assert!(mesh::signed_volume(&lps) > 0.0);
    assert!(
        (mesh::signed_volume(&lps) - mesh::signed_volume(&ras)).abs()
            < 1e-9 * mesh::signed_volume(&ras)
    );
}

// ---------------------------------------------------------------- issue 14

const STRICT: &str = "\
name: strict
input: vol.nii.gz
output: out.ply
stages:
  - load: {}
  - threshold: { lower: 50 }
  - marching_cubes: {}
  - write_ply: {}
  - volume_check: { reference: voxels, tolerance: 0.00001 }
";

#[test]
fn failed_run_leaves_an_earlier_output_untouched_and_says_so() {
    let dir = Dir::new("pipe-keep");
    write_sphere(&dir.join("vol.nii.gz"), [20, 20, 20], [1.0; 3]);
    std::fs::write(dir.join("p.yaml"), STRICT).unwrap();
    let earlier = b"an earlier run's surface".to_vec();
    std::fs::write(dir.join("out.ply"), &earlier).unwrap();
    let out = medsurf(["run", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&out, 3);
    assert_eq!(std::fs::read(dir.join("out.ply")).unwrap(), earlier);
    let rep = report(&dir.join("out.report.json"));
    assert_eq!(rep["status"], "failed");
    assert!(rep["output"].is_null());
    let kept = dir.join("out.ply").display().to_string();
    assert_eq!(rep["untouched_outputs"], serde_json::json!([kept]));
    let w = rep["warnings"].as_array().unwrap();
    assert!(
        w.iter()
            .any(|w| w.as_str().unwrap().contains("was left as it was")),
        "{w:?}"
    );
    assert!(stderr(&out).contains("left as it was"), "{}", stderr(&out));
    assert!(dir.listing().iter().all(|f| !f.contains("staged")));
    // Without an earlier file the list is empty and nothing appears.
    std::fs::remove_file(dir.join("out.ply")).unwrap();
    assert_exit(&medsurf(["run", dir.join("p.yaml").to_str().unwrap()]), 3);
    assert!(!dir.join("out.ply").exists());
    let rep = report(&dir.join("out.report.json"));
    assert_eq!(rep["untouched_outputs"], serde_json::json!([]));
}

#[test]
fn failed_commit_puts_the_earlier_outputs_back() {
    // Every stage succeeds, the PLY is renamed into place first, then the picture's rename
    // fails (a folder stands at its path): the earlier PLY must come back.
    let dir = Dir::new("pipe-commit");
    write_sphere(&dir.join("vol.nii.gz"), [16, 16, 16], [1.0; 3]);
    let yaml = "\
name: commit
input: vol.nii.gz
output: out.ply
stages:
  - load: {}
  - threshold: { lower: 50 }
  - marching_cubes: {}
  - write_ply: {}
  - render: { output: taken.png, width: 64, height: 64 }
";
    std::fs::write(dir.join("p.yaml"), yaml).unwrap();
    std::fs::create_dir(dir.join("taken.png")).unwrap();
    let earlier = b"earlier".to_vec();
    std::fs::write(dir.join("out.ply"), &earlier).unwrap();
    let out = medsurf(["run", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&out, 1);
    assert!(stderr(&out).contains("taken.png"), "{}", stderr(&out));
    assert_eq!(std::fs::read(dir.join("out.ply")).unwrap(), earlier);
    assert!(
        dir.listing()
            .iter()
            .all(|f| !f.contains("staged") && !f.contains("previous")),
        "{:?}",
        dir.listing()
    );
    let rep = report(&dir.join("out.report.json"));
    let kept = rep["untouched_outputs"].as_array().unwrap();
    assert!(
        kept.iter()
            .any(|k| k.as_str().unwrap().ends_with("out.ply")),
        "{kept:?}"
    );
    // With the folder gone the same run commits both, replacing the earlier PLY.
    std::fs::remove_dir(dir.join("taken.png")).unwrap();
    assert_exit(&medsurf(["run", dir.join("p.yaml").to_str().unwrap()]), 0);
    assert!(read_mesh(dir.join("out.ply")).unwrap().n_faces() > 0);
    assert!(dir.join("taken.png").is_file());
    assert!(dir.listing().iter().all(|f| !f.contains("previous")));
}

#[test]
fn volume_check_tolerance_is_a_fraction_below_one_half() {
    // `tolerance: 1` (meant as 1 %) is refused at its own line.
    let e = invalid(
        "tol-1",
        &BASIC.replace("tolerance: 0.02", "tolerance: 1"),
        &[],
    );
    assert!(
        e.contains("line 10 column") && e.contains("0.01") && e.contains("100 %"),
        "{e}"
    );
    let e = invalid(
        "tol-half",
        &BASIC.replace("tolerance: 0.02", "tolerance: 0.5"),
        &[],
    );
    assert!(e.contains("tolerance"), "{e}");
    // Through --set as well.
    let e = invalid("tol-set", BASIC, &["--set", "volume_check.tolerance=2"]);
    assert!(e.contains("tolerance") && e.contains("200 %"), "{e}");
    // Just below is a (loose) check that validates.
    let file = Path::new("/nonexistent/p.yaml");
    let loose = BASIC.replace("tolerance: 0.02", "tolerance: 0.49");
    assert!(Pipeline::from_str(&loose, file, &RunOverrides::default()).is_ok());
    // The key's column, not the stage's: the stage starts at column 5.
    let text = BASIC.replace("tolerance: 0.02", "tolerance: 1");
    let err = Pipeline::from_str(&text, file, &RunOverrides::default()).unwrap_err();
    let line = text.lines().nth(9).unwrap();
    let col = line.find("1 }").unwrap() + 1;
    assert!(
        err.to_string().contains(&format!("line 10 column {col}")),
        "{err}"
    );
}

#[test]
fn yaml_errors_say_error_once() {
    for (name, yaml) in [
        ("unclosed", "name: x\nstages:\n  - load: {\n"),
        ("type", &*BASIC.replace("lower: 50", "lower: fifty")),
    ] {
        let e = invalid(name, yaml, &[]);
        assert_eq!(e.matches("error:").count(), 1, "{e}");
        assert!(e.starts_with("medsurf: error: "), "{e}");
        assert!(e.contains("line "), "{e}");
    }
}

#[test]
fn disagreeing_sform_and_qform_warn_in_the_report_and_once_on_stderr() {
    let dir = Dir::new("pipe-xforms");
    let vol = dir.join("vol.nii.gz");
    write_sphere(&vol, [16, 16, 16], [1.0; 3]);
    // Move the qform (quaternion offsets at bytes 268..280) 2 mm along x.
    let mut b = Vec::new();
    std::io::Read::read_to_end(
        &mut flate2::read::GzDecoder::new(std::fs::File::open(&vol).unwrap()),
        &mut b,
    )
    .unwrap();
    let x = f32::from_le_bytes(b[268..272].try_into().unwrap());
    b[268..272].copy_from_slice(&(x + 2.0).to_le_bytes());
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut e, &b).unwrap();
    std::fs::write(&vol, e.finish().unwrap()).unwrap();
    std::fs::write(dir.join("p.yaml"), STRICT.replace("0.00001", "0.2")).unwrap();
    let out = medsurf(["run", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&out, 0);
    let rep = report(&dir.join("out.report.json"));
    let d = rep["sform_qform_difference_mm"].as_f64().unwrap();
    assert!((d - 2.0).abs() < 1e-5, "{d}");
    let (s, q) = (&rep["sform"], &rep["qform"]);
    assert_eq!(rep["affine"], *s);
    let dx = q[0][3].as_f64().unwrap() - s[0][3].as_f64().unwrap();
    assert!((dx - 2.0).abs() < 1e-5, "{dx}");
    let w = rep["warnings"].as_array().unwrap();
    assert_eq!(
        w.iter()
            .filter(|w| w.as_str().unwrap().contains("disagree"))
            .count(),
        1,
        "{w:?}"
    );
    // On stderr once (the reader logs its warnings; the pipeline does not repeat them).
    assert_eq!(
        stderr(&out).matches("disagree").count(),
        1,
        "{}",
        stderr(&out)
    );
}

#[test]
fn single_commands_check_the_output_folder_before_any_work() {
    let dir = Dir::new("cli-outdir");
    let mesh = crate::util::repo_path("tests/data/meshes/sphere.ply");
    let missing = dir.join("missing/dir/x.ply");
    let m = mesh.to_str().unwrap();
    let x = missing.to_str().unwrap();
    let png = dir.join("missing/p.png");
    let nii = dir.join("missing/v.nii.gz");
    let vol = crate::util::repo_path("tests/data/volumes/standard.nii.gz");
    let cases: Vec<Vec<&str>> = vec![
        vec!["denoise", m, "-o", x],
        vec!["denoise", m, "-o", x, "--method", "taubin"],
        vec!["noise", m, "-o", x, "--sigma", "0.1"],
        vec!["colorize", m, "-o", x],
        vec!["render", m, "-o", png.to_str().unwrap()],
        vec!["phantom", "--shape", "sphere", "-o", nii.to_str().unwrap()],
        vec!["extract", vol.to_str().unwrap(), "-o", x, "--lower", "100"],
    ];
    for args in cases {
        let t = std::time::Instant::now();
        let out = medsurf(&args);
        let e = stderr(&out);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            e.contains("does not exist") && e.contains("create it first"),
            "{args:?}: {e}"
        );
        assert!(t.elapsed().as_secs_f64() < 5.0, "{args:?} worked first");
        assert!(!dir.join("missing").exists());
    }
}

/// `volume` averaged over blocks of `k` x `k` x `k` voxels (the partial-volume sampling of a
/// scanner with `k` times the voxel size); the new voxel `j` sits at old index `k j + (k-1)/2`.
fn average_blocks(volume: &Volume<f32>, k: usize) -> Volume<f32> {
    let [nx, ny, nz] = volume.dims();
    let [mx, my, mz] = [nx / k, ny / k, nz / k];
    let mut data = vec![0f32; mx * my * mz];
    for (l, out) in data.iter_mut().enumerate() {
        let (i, j, kk) = (l % mx, (l / mx) % my, l / (mx * my));
        let mut s = 0.0;
        for c in 0..k {
            for b in 0..k {
                for a in 0..k {
                    s += f64::from(*volume.get(k * i + a, k * j + b, k * kk + c));
                }
            }
        }
        *out = (s / (k * k * k) as f64) as f32;
    }
    let mut scale = Matrix4::identity();
    for d in 0..3 {
        scale[(d, d)] = k as f64;
        scale[(d, 3)] = (k as f64 - 1.0) / 2.0;
    }
    Volume::new([mx, my, mz], data, volume.voxel_to_world() * scale).unwrap()
}

/// The scalar surface of a clean image on a near-isotropic grid is the image's own smooth
/// interpolant: the staircase pass and the `auto` noise pass are skipped. On the MNI152
/// white-matter probability map averaged to 3 mm (a real map without noise;
/// `tests/data/volumes/mni_wm_block.nii.gz`) that keeps the gyri: the angle and distance to the
/// 1 mm map's surface are pinned at their measured values. The same image with noise added
/// keeps both passes.
#[test]
fn a_clean_near_isotropic_image_skips_both_passes() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let dir = Dir::new("pipe-clean-image");
    let block = crate::util::repo_path("tests/data/volumes/mni_wm_block.nii.gz");
    let fine = medsurf::volume::read_volume(&block, &Default::default())
        .unwrap()
        .volume;
    let truth = dir.join("truth.ply");
    let o = medsurf([
        "-q",
        "extract",
        block.to_str().unwrap(),
        "-o",
        truth.to_str().unwrap(),
        "--lower",
        "127.5",
        "--surface",
        "scalar",
    ]);
    assert_exit(&o, 0);
    let truth = read_mesh(&truth).unwrap();
    let coarse = average_blocks(&fine, 3);
    let yaml = "\
name: wm
input: us.nii.gz
output: us.ply
stages:
  - load: {}
  - threshold: { lower: 127.5, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: scalar }
  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: auto }
  - write_ply: {}
";
    let run = |v: &Volume<f32>| {
        write_nifti(&dir.join("us.nii.gz"), v, &WriteOptions::default()).unwrap();
        let p = Pipeline::from_str(yaml, &dir.join("p.yaml"), &RunOverrides::default()).unwrap();
        let (report, result) = p.run();
        result.unwrap();
        let v = serde_json::to_value(&report).unwrap();
        let out = read_mesh(dir.join("us.ply")).unwrap();
        let m = medsurf::metrics::compare(&out, &truth).unwrap();
        (v, m.msae_deg, m.mean_vertex_distance)
    };
    let (v, msae, dist) = run(&coarse);
    eprintln!("clean: MSAE {msae}, distance {dist}");
    let noise = &v["stages"][2]["image_noise"];
    assert!(
        noise["relative"].as_f64().unwrap() < medsurf::volume::CLEAN_IMAGE_NOISE,
        "{noise}"
    );
    for pass in [3, 4] {
        assert!(
            v["stages"][pass]["skipped"].is_string(),
            "{}",
            v["stages"][pass]
        );
        assert!(v["stages"][pass]["denoise"].is_null());
    }
    // Measured 2026-12-24: 23.4 deg and 0.362 mm (whole surfaces, the block's caps included);
    // with both passes, as before the image was measured, 30.5 deg and 0.690 mm; with the
    // noise pass's light form, 23.9 deg and 0.490 mm.
    assert!(msae < 1.05 * 23.40, "MSAE {msae}");
    assert!(dist < 1.05 * 0.3621, "distance {dist}");
    // Gaussian noise of 5 % of the map's range: not clean, both passes run.
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let g = Normal::new(0.0, 0.05 * 255.0).unwrap();
    let noisy = coarse
        .with_data(
            coarse
                .data()
                .iter()
                .map(|&x| x + g.sample(&mut rng) as f32)
                .collect(),
        )
        .unwrap();
    let (v, _, _) = run(&noisy);
    let noise = &v["stages"][2]["image_noise"];
    assert!(
        noise["relative"].as_f64().unwrap() > 2.0 * medsurf::volume::CLEAN_IMAGE_NOISE,
        "{noise}"
    );
    for pass in [3, 4] {
        assert!(
            v["stages"][pass]["skipped"].is_null(),
            "{}",
            v["stages"][pass]
        );
    }
    assert!(v["stages"][4]["denoise"]["auto"].is_object());
}

/// A capsule along z: an icosphere of radius 8 mm whose halves are moved 15 mm apart (the
/// equator's triangles stretched into the cylinder).
fn capsule() -> TriMesh {
    let s = mesh::shapes::icosphere(4, 8.0);
    let positions = s
        .positions()
        .iter()
        .map(|p| {
            let mut q = *p;
            q.z += if p.z > 0.0 { 15.0 } else { -15.0 };
            q
        })
        .collect();
    TriMesh::new(positions, s.faces().to_vec()).unwrap()
}

#[test]
fn a_speckled_image_whose_surface_reads_smooth_keeps_its_grid_and_the_full_noise_pass() {
    // A large smooth shape under the simulator's speckle of 0.25 at 0.5 x 0.5 x 2 mm: its
    // marching-cubes surface reads a noise estimate below `upsample: auto`'s limit, the image
    // itself reads 0.37. Upsampled, with the light noise pass, it came out at 1.8 x windowed
    // sinc's MSAE (docs/results.md, "Speckled images that read smooth").
    use medsurf::volume::{MeshPhantomParams, phantom_from_mesh};
    let dir = Dir::new("pipe-speckled-smooth");
    let params = MeshPhantomParams {
        spacing: [0.5, 0.5, 2.0],
        blur: 0.75,
        speckle: 0.25,
        seed: 5,
        ..Default::default()
    };
    let vol = phantom_from_mesh(&capsule(), &params).unwrap().volume;
    write_nifti(&dir.join("us.nii.gz"), &vol, &WriteOptions::default()).unwrap();
    let yaml = "\
name: capsule
input: us.nii.gz
output: us.ply
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: scalar, upsample: auto }
  - denoise: { name: staircase, preset: staircase }
  - denoise: { name: noise, preset: auto }
  - write_ply: {}
";
    let p = Pipeline::from_str(yaml, &dir.join("p.yaml"), &RunOverrides::default()).unwrap();
    let (report, result) = p.run();
    result.unwrap();
    let v = serde_json::to_value(&report).unwrap();
    let up = &v["stages"][2]["upsampled"];
    // The surface alone would have let it through; the image does not.
    assert!(
        up["source_noise_sigma"].as_f64().unwrap()
            < medsurf::surface::upsample::UPSAMPLE_MAX_SOURCE_NOISE,
        "{up}"
    );
    assert!(
        up["image_noise"].as_f64().unwrap() >= medsurf::surface::upsample::UPSAMPLE_MAX_IMAGE_NOISE,
        "{up}"
    );
    assert_eq!(up["applied"], false, "{up}");
    // So the staircase pass runs, and the noise pass runs in full (two external iterations),
    // not the light pass of a clean source.
    assert!(v["stages"][3]["skipped"].is_null(), "{}", v["stages"][3]);
    let noise = &v["stages"][4]["denoise"];
    assert_eq!(
        noise["params"]["external_iterations"], 2,
        "{}",
        noise["auto"]
    );
    // On the surface's reading alone the light pass would have run.
    assert!(
        noise["auto"]["source_noise_sigma"].as_f64().unwrap()
            < medsurf::denoise::adapt::CLEAN_SOURCE_NOISE,
        "{}",
        noise["auto"]
    );
}

/// Writes `data` as `dir/vol.nii.gz` (identity affine), runs `dir/p.yaml` on it (exit 0
/// expected), and returns the output and the report `dir/out.report.json`.
fn run_on_volume(
    dir: &Dir,
    dims: [usize; 3],
    data: Vec<f32>,
) -> (std::process::Output, serde_json::Value) {
    let v = Volume::new(dims, data, Matrix4::identity()).unwrap();
    write_nifti(&dir.join("vol.nii.gz"), &v, &WriteOptions::default()).unwrap();
    let out = medsurf(["run", dir.join("p.yaml").to_str().unwrap()]);
    assert_exit(&out, 0);
    let rep = report(&dir.join("out.report.json"));
    (out, rep)
}

/// `fill_holes` on a closed shell (a hollow cube, as a skull or a cyst wall) fills its cavity:
/// with a wall of 2 voxels the cavity (12^3) is 73 % of the wall, and the report, stderr and
/// `medsurf extract` say so once, with what to do; a wall of 4 voxels (a cavity of 14 %) and
/// a shell left unfilled give no warning.
#[test]
fn hole_filling_that_fills_a_shell_warns() {
    let dir = Dir::new("pipe-shell");
    let dims = [24, 24, 24];
    for (wall, fill, warns) in [(2, true, true), (4, true, false), (2, false, false)] {
        let yaml = format!(
            "name: shell\ninput: vol.nii.gz\noutput: out.ply\nstages:\n  - load: {{}}\n  \
             - threshold: {{ lower: 50, fill_holes: {fill} }}\n  - marching_cubes: {{ surface: mask }}\n  \
             - write_ply: {{}}\n"
        );
        std::fs::write(dir.join("p.yaml"), yaml).unwrap();
        let mut data = vec![0f32; dims[0] * dims[1] * dims[2]];
        let inside = |x: usize, lo: usize, hi: usize| (lo..hi).contains(&x);
        for k in 0..24 {
            for j in 0..24 {
                for i in 0..24 {
                    let outer = [i, j, k].iter().all(|&x| inside(x, 4, 20));
                    let cavity = [i, j, k].iter().all(|&x| inside(x, 4 + wall, 20 - wall));
                    if outer && !cavity {
                        data[i + 24 * (j + 24 * k)] = 100.0;
                    }
                }
            }
        }
        let (out, rep) = run_on_volume(&dir, dims, data);
        let seg = &rep["stages"][1]["segmentation"];
        let cavity = if fill { (16 - 2 * wall).pow(3) } else { 0 };
        assert_eq!(seg["voxels_filled"], cavity);
        assert_eq!(
            seg["voxels"],
            16usize.pow(3) - (16 - 2 * wall).pow(3) + cavity
        );
        let said = |text: &str| text.matches("may be a shell").count();
        let w: Vec<&str> = rep["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap())
            .collect();
        assert_eq!(
            w.iter().map(|w| said(w)).sum::<usize>(),
            usize::from(warns),
            "{w:?}"
        );
        assert_eq!(said(&stderr(&out)), usize::from(warns), "{}", stderr(&out));
        if warns {
            assert!(w[0].contains("added 1728 voxels in 1 enclosed"), "{}", w[0]);
            assert!(
                w[0].contains("73 %") && w[0].contains("`fill_holes: false`"),
                "{}",
                w[0]
            );
        }
        let mut args = vec![
            "extract".to_string(),
            dir.join("vol.nii.gz").display().to_string(),
            "-o".into(),
            dir.join("e.ply").display().to_string(),
            "--lower".into(),
            "50".into(),
            "--report".into(),
            dir.join("e.json").display().to_string(),
        ];
        if fill {
            args.push("--fill-holes".into());
        }
        let e = medsurf(&args);
        assert_exit(&e, 0);
        let er = report(&dir.join("e.json"));
        assert_eq!(er["voxels_filled"], cavity);
        let ew = er["warnings"].as_array().unwrap();
        assert_eq!(ew.len(), usize::from(warns), "{ew:?}");
        if warns {
            let text = ew[0].as_str().unwrap();
            assert!(text.contains("leaving out `--fill-holes`"), "{text}");
        }
    }
}

/// `largest_component` on a structure in pieces (four beads, as a thin vessel across thick
/// slices breaks up at the threshold) keeps one of them: the report and stderr say so once,
/// with what to do. One bead larger than the other three together gives no warning.
#[test]
fn a_largest_component_that_discards_most_of_the_foreground_warns() {
    let dir = Dir::new("pipe-pieces");
    let yaml = "\
name: pieces
input: vol.nii.gz
output: out.ply
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true }
  - marching_cubes: { surface: mask }
  - write_ply: {}
";
    std::fs::write(dir.join("p.yaml"), yaml).unwrap();
    let dims = [16, 16, 48];
    for (first_side, warns) in [(4, true), (8, false)] {
        let mut data = vec![0f32; dims[0] * dims[1] * dims[2]];
        for bead in 0..4 {
            let side = if bead == 0 { first_side } else { 4 };
            let z0 = 2 + 11 * bead;
            for k in z0..z0 + side {
                for j in 4..4 + side {
                    for i in 4..4 + side {
                        data[i + dims[0] * (j + dims[1] * k)] = 100.0;
                    }
                }
            }
        }
        let (out, rep) = run_on_volume(&dir, dims, data);
        let seg = &rep["stages"][1]["segmentation"];
        assert_eq!(seg["voxels"], first_side * first_side * first_side);
        assert_eq!(seg["voxels_removed"], 3 * 64);
        assert_eq!(seg["components_removed"], 3);
        let w = rep["warnings"].as_array().unwrap();
        let n = w
            .iter()
            .filter(|w| w.as_str().unwrap().contains("broken into pieces"))
            .count();
        assert_eq!(n, usize::from(warns), "{w:?}");
        assert_eq!(
            stderr(&out).matches("broken into pieces").count(),
            usize::from(warns),
            "{}",
            stderr(&out)
        );
        // `medsurf extract` says the same.
        let e = medsurf([
            "extract",
            dir.join("vol.nii.gz").to_str().unwrap(),
            "-o",
            dir.join("e.ply").to_str().unwrap(),
            "--lower",
            "50",
            "--largest-component",
            "--report",
            dir.join("e.json").to_str().unwrap(),
        ]);
        assert_exit(&e, 0);
        let er = report(&dir.join("e.json"));
        assert_eq!(er["voxels_removed"], 3 * 64);
        let ew = er["warnings"].as_array().unwrap();
        assert_eq!(ew.len(), usize::from(warns), "{ew:?}");
        assert_eq!(
            stderr(&e).matches("broken into pieces").count(),
            usize::from(warns)
        );
        if warns {
            let text = ew[0].as_str().unwrap();
            assert!(text.contains("leaving out `--largest-component`"), "{text}");
        }
        if warns {
            let text = w[0].as_str().unwrap();
            assert!(
                text.contains("kept 64 voxels and 192 were discarded"),
                "{text}"
            );
            assert!(text.contains("75 %"), "{text}");
            assert!(text.contains("largest_component: false"), "{text}");
        }
    }
}
