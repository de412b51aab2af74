//! `medsurf batch`: a table of subjects through one pipeline, on phantoms made in code: failing
//! rows, reruns that skip up-to-date subjects, changed parameters or inputs that rerun, the same
//! bytes as `medsurf run`, and table errors that name the line.

use crate::util::{Dir, assert_exit, medsurf, stderr, stdout};
use medsurf::volume::nifti_write::{WriteOptions, write_nifti};
use medsurf::volume::phantom::{PhantomParams, PhantomShape, phantom};
use std::path::Path;
use std::time::{Duration, SystemTime};

const PIPELINE: &str = "\
name: cohort
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: mask }
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - denoise: { name: noise, preset: noise, max_vars: 20, external_iterations: 1 }
  - volume_check: { reference: marching_cubes, tolerance: 0.02 }
  - write_ply: {}
";

/// Inputs relative to the table's folder; `broken` is not a volume, `strict` fails its volume
/// check (exit 3) through its own overrides.
const TABLE: &str = "\
subject\tinput\tthreshold.lower\tvolume_check.reference\tvolume_check.tolerance
# a comment line
sphere\tvols/sphere.nii.gz\t\t\t
ellipsoid\tvols/ellipsoid.nii.gz\t40\t\t

broken\tvols/broken.nii.gz\t\t\t
strict\tvols/sphere.nii.gz\t\tvoxels\t0.00001
";

fn write_phantom(path: &Path, shape: PhantomShape, dims: [usize; 3], spacing: [f64; 3]) {
    let p = phantom(&PhantomParams {
        shape,
        dims,
        spacing,
        ..Default::default()
    })
    .unwrap();
    write_nifti(path, &p.volume, &WriteOptions::default()).unwrap();
}

/// A folder with the pipeline, the table and its volumes.
fn cohort(name: &str) -> Dir {
    let dir = Dir::new(name);
    std::fs::create_dir_all(dir.join("tables/vols")).unwrap();
    write_phantom(
        &dir.join("tables/vols/sphere.nii.gz"),
        PhantomShape::Sphere,
        [16, 16, 16],
        [1.0; 3],
    );
    write_phantom(
        &dir.join("tables/vols/ellipsoid.nii.gz"),
        PhantomShape::Ellipsoid,
        [18, 16, 16],
        [1.0, 1.0, 1.5],
    );
    std::fs::write(dir.join("tables/vols/broken.nii.gz"), b"not a volume").unwrap();
    std::fs::write(dir.join("p.yaml"), PIPELINE).unwrap();
    std::fs::write(dir.join("tables/cohort.tsv"), TABLE).unwrap();
    dir
}

fn batch(dir: &Dir, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "batch".to_string(),
        dir.join("tables/cohort.tsv").display().to_string(),
        "--pipeline".into(),
        dir.join("p.yaml").display().to_string(),
        "--outdir".into(),
        dir.join("out").display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    medsurf(&args)
}

/// summary.tsv as rows of cells, header first.
fn summary(dir: &Dir) -> Vec<Vec<String>> {
    std::fs::read_to_string(dir.join("out/summary.tsv"))
        .unwrap()
        .lines()
        .map(|l| l.split('\t').map(str::to_string).collect())
        .collect()
}

fn row<'a>(rows: &'a [Vec<String>], subject: &str) -> &'a [String] {
    rows.iter().find(|r| r[0] == subject).unwrap()
}

fn report(dir: &Dir, subject: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join(&format!("out/{subject}.report.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn mtime(path: &Path) -> SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

#[test]
fn batch_runs_every_subject_and_reruns_only_what_changed() {
    let dir = cohort("batch-cohort");
    // First run: two subjects at once on two threads; two rows fail, the others do not stop.
    let out = batch(&dir, &["--jobs", "2", "--threads", "2"]);
    assert_exit(&out, 1);
    let err = stderr(&out);
    assert!(err.contains("broken: failed (exit 1)"), "{err}");
    assert!(err.contains("strict: failed (exit 3)"), "{err}");
    assert!(err.contains("2 of 4 subjects failed"), "{err}");
    let rows = summary(&dir);
    assert_eq!(
        rows[0].join(" "),
        "subject status exit_code faces volume_mm3 volume_change self_intersections seconds"
    );
    let order: Vec<&str> = rows[1..].iter().map(|r| r[0].as_str()).collect();
    assert_eq!(order, ["sphere", "ellipsoid", "broken", "strict"]);
    for s in ["sphere", "ellipsoid"] {
        let r = row(&rows, s);
        assert_eq!((r[1].as_str(), r[2].as_str()), ("ok", "0"), "{r:?}");
        let rep = report(&dir, s);
        let last = rep["stages"]
            .as_array()
            .unwrap()
            .iter()
            .rev()
            .find(|st| st["faces"].is_u64())
            .unwrap();
        assert_eq!(r[3], last["faces"].to_string());
        assert_eq!(r[4], format!("{:.3}", last["volume_mm3"].as_f64().unwrap()));
        assert!(r[5].parse::<f64>().unwrap().abs() < 0.02, "{r:?}");
        assert_eq!(r[6], "0");
        assert!(dir.join(&format!("out/{s}.ply")).is_file());
    }
    assert_eq!(row(&rows, "broken")[1..4], ["failed", "1", ""]);
    let strict = row(&rows, "strict");
    assert_eq!(strict[1..3], ["failed", "3"]);
    assert!(strict[3].parse::<u64>().unwrap() > 0, "{strict:?}");
    for s in ["broken", "strict"] {
        assert!(!dir.join(&format!("out/{s}.ply")).exists());
        assert_eq!(report(&dir, s)["status"], "failed");
    }
    let left: Vec<String> = std::fs::read_dir(dir.join("out"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left.len(),
        7,
        "two surfaces, four reports, the summary: {left:?}"
    );

    // The same bytes as `medsurf run` with the row's input, overrides and one thread.
    let alone = dir.join("alone.ply");
    let o = medsurf([
        "run",
        dir.join("p.yaml").to_str().unwrap(),
        "--input",
        dir.join("tables/vols/ellipsoid.nii.gz").to_str().unwrap(),
        "--output",
        alone.to_str().unwrap(),
        "--set",
        "threshold.lower=40",
        "--threads",
        "1",
    ]);
    assert_exit(&o, 0);
    assert!(
        std::fs::read(&alone).unwrap() == std::fs::read(dir.join("out/ellipsoid.ply")).unwrap()
    );
    let alone_report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("alone.report.json")).unwrap())
            .unwrap();
    assert_eq!(
        alone_report["params_sha256"],
        report(&dir, "ellipsoid")["params_sha256"]
    );

    // Rerun: the good subjects are skipped and say so; the failed ones run again.
    let before = (
        mtime(&dir.join("out/sphere.ply")),
        std::fs::read(dir.join("out/sphere.report.json")).unwrap(),
    );
    let rows_before = summary(&dir);
    let out = batch(&dir, &["--jobs", "2"]);
    assert_exit(&out, 1);
    let err = stderr(&out);
    assert!(err.contains("sphere: up to date"), "{err}");
    assert!(err.contains("ellipsoid: up to date"), "{err}");
    assert!(err.contains("strict: failed (exit 3)"), "{err}");
    assert!(err.contains("(2 up to date, skipped)"), "{err}");
    assert_eq!(mtime(&dir.join("out/sphere.ply")), before.0);
    assert_eq!(
        std::fs::read(dir.join("out/sphere.report.json")).unwrap(),
        before.1
    );
    let rows = summary(&dir);
    assert_eq!(row(&rows, "sphere"), row(&rows_before, "sphere"));
    assert_eq!(row(&rows, "ellipsoid"), row(&rows_before, "ellipsoid"));

    // A changed parameter reruns that subject only.
    let hash = report(&dir, "ellipsoid")["params_sha256"].clone();
    std::fs::write(
        dir.join("tables/cohort.tsv"),
        TABLE.replace("ellipsoid.nii.gz\t40", "ellipsoid.nii.gz\t45"),
    )
    .unwrap();
    let out = batch(&dir, &[]);
    let err = stderr(&out);
    assert!(err.contains("ellipsoid: ok"), "{err}");
    assert!(err.contains("sphere: up to date"), "{err}");
    assert_ne!(report(&dir, "ellipsoid")["params_sha256"], hash);
    assert_eq!(mtime(&dir.join("out/sphere.ply")), before.0);

    // A new modification time of the input reruns its subject.
    let later = SystemTime::now() + Duration::from_secs(5);
    std::fs::File::options()
        .write(true)
        .open(dir.join("tables/vols/sphere.nii.gz"))
        .unwrap()
        .set_modified(later)
        .unwrap();
    let err = stderr(&batch(&dir, &[]));
    assert!(err.contains("sphere: ok"), "{err}");
    assert!(err.contains("ellipsoid: up to date"), "{err}");

    // --force runs everything.
    let err = stderr(&batch(&dir, &["--force", "--jobs", "3"]));
    assert!(!err.contains(": up to date"), "{err}");
    assert!(
        err.contains("sphere: ok") && err.contains("ellipsoid: ok"),
        "{err}"
    );

    // --summary-only rebuilds the same summary from the reports, running nothing.
    let written = std::fs::read(dir.join("out/summary.tsv")).unwrap();
    std::fs::remove_file(dir.join("out/summary.tsv")).unwrap();
    let out = batch(&dir, &["--summary-only"]);
    assert_exit(&out, 0);
    assert!(!stderr(&out).contains(": ok"), "{}", stderr(&out));
    assert!(std::fs::read(dir.join("out/summary.tsv")).unwrap() == written);

    // --plan: one JSON line per subject with what `medsurf run` needs.
    let out = batch(&dir, &["--plan"]);
    assert_exit(&out, 0);
    let lines: Vec<serde_json::Value> = stdout(&out)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    let e = &lines[1];
    assert_eq!(e["subject"], "ellipsoid");
    assert_eq!(e["line"], 4);
    assert_eq!(e["sets"], serde_json::json!(["threshold.lower=45"]));
    assert_eq!(
        e["params_sha256"],
        report(&dir, "ellipsoid")["params_sha256"]
    );
    assert_eq!(e["voxels"], 18 * 16 * 16);
    assert!(
        e["input"]
            .as_str()
            .unwrap()
            .ends_with("tables/vols/ellipsoid.nii.gz")
    );
    assert_eq!(lines[2]["voxels"], serde_json::Value::Null);

    // A rerun that fails never deletes or replaces the surface of an earlier run: the
    // ellipsoid, now held to a volume check it fails, keeps its surface byte for byte; its
    // report says `failed` and lists the surface under `untouched_outputs`, its row is failed,
    // and the next rerun runs it again.
    let surface = dir.join("out/ellipsoid.ply");
    let old = std::fs::read(&surface).unwrap();
    std::fs::write(
        dir.join("tables/cohort.tsv"),
        TABLE.replace(
            "ellipsoid.nii.gz\t40\t\t",
            "ellipsoid.nii.gz\t45\tvoxels\t0.00001",
        ),
    )
    .unwrap();
    let out = batch(&dir, &[]);
    assert_exit(&out, 1);
    let err = stderr(&out);
    assert!(err.contains("ellipsoid: failed (exit 3)"), "{err}");
    assert!(
        std::fs::read(&surface).unwrap() == old,
        "the old surface changed"
    );
    let rep = report(&dir, "ellipsoid");
    assert_eq!(rep["status"], "failed");
    assert_eq!(rep["output"], serde_json::Value::Null);
    assert_eq!(
        rep["untouched_outputs"],
        serde_json::json!([surface.display().to_string()])
    );
    assert_eq!(row(&summary(&dir), "ellipsoid")[1..3], ["failed", "3"]);
    let err = stderr(&batch(&dir, &[]));
    assert!(err.contains("ellipsoid: failed (exit 3)"), "{err}");
    assert!(!err.contains("ellipsoid: up to date"), "{err}");
}

#[test]
fn bad_tables_name_the_line() {
    let dir = cohort("batch-bad");
    let bad = |table: &str| -> String {
        std::fs::write(dir.join("tables/bad.tsv"), table).unwrap();
        let out = medsurf([
            "batch",
            dir.join("tables/bad.tsv").to_str().unwrap(),
            "--pipeline",
            dir.join("p.yaml").to_str().unwrap(),
            "--outdir",
            dir.join("bad-out").to_str().unwrap(),
        ]);
        assert_exit(&out, 2);
        assert!(!dir.join("bad-out").exists(), "nothing runs on a bad table");
        stderr(&out)
    };
    let e = bad("subject,input\na,vols/sphere.nii.gz\n");
    assert!(
        e.contains("bad.tsv: line 1: no `subject` column") && e.contains("tabs"),
        "{e}"
    );
    let e = bad("subject\tinput\tthreshold.lowr\na\tvols/sphere.nii.gz\t\n");
    assert!(
        e.contains("line 1: column `threshold.lowr`") && e.contains("did you mean `lower`"),
        "{e}"
    );
    let e = bad("subject\tinput\tnoise.delta\n# c\n\na\tvols/sphere.nii.gz\tmany\n");
    assert!(
        e.contains("line 4: subject `a`, column `noise.delta`, value `many`"),
        "{e}"
    );
    let e = bad("subject\tinput\ns1\tvols/sphere.nii.gz\nS1\tvols/sphere.nii.gz\n");
    assert!(
        e.contains("line 3: subject `S1` is already on line 2"),
        "{e}"
    );
    let e = bad("subject\tinput\n../up\tvols/sphere.nii.gz\n");
    assert!(
        e.contains("line 2: subject `../up` cannot name the output files"),
        "{e}"
    );
    let e = bad("subject\tinput\na\tvols/sphere.nii.gz\textra\n");
    assert!(e.contains("line 2: 3 fields, but the header has 2"), "{e}");
    let e = bad("subject\tinput\tthreshold.lower\na\t\t3\n");
    assert!(
        e.contains("line 2: subject `a`: the `input` cell is empty"),
        "{e}"
    );
    let e = bad("subject\tinput\n");
    assert!(e.contains("no subjects"), "{e}");
    // A value the stage refuses names the row, then the pipeline's own message.
    let e = bad("subject\tinput\tthreshold.label\na\tvols/sphere.nii.gz\t3\n");
    assert!(
        e.contains("line 2 (subject `a`)") && e.contains("threshold"),
        "{e}"
    );

    // A stage writing a fixed file would be overwritten by every subject: refused, unless each
    // row names its own.
    std::fs::write(
        dir.join("render.yaml"),
        format!("{PIPELINE}  - render: {{ output: sheet.png }}\n"),
    )
    .unwrap();
    let plan = |table: &str| {
        std::fs::write(dir.join("tables/r.tsv"), table).unwrap();
        medsurf([
            "batch",
            dir.join("tables/r.tsv").to_str().unwrap(),
            "--pipeline",
            dir.join("render.yaml").to_str().unwrap(),
            "--outdir",
            dir.join("r-out").to_str().unwrap(),
            "--plan",
        ])
    };
    let out = plan("subject\tinput\na\tvols/sphere.nii.gz\nb\tvols/ellipsoid.nii.gz\n");
    assert_exit(&out, 2);
    let e = stderr(&out);
    assert!(
        e.contains("line 3: subjects `a` (line 2) and `b` would both write")
            && e.contains("`render.output` column"),
        "{e}"
    );
    let out = plan(
        "subject\tinput\trender.output\na\tvols/sphere.nii.gz\ta.png\nb\tvols/ellipsoid.nii.gz\tb.png\n",
    );
    assert_exit(&out, 0);
    assert!(stdout(&out).contains("a.png"), "{}", stdout(&out));
}
