//! Untrusted input: every file of the committed fuzz corpus (`fuzz/corpus/`) and every crash
//! the fuzzers found (`fuzz/regressions/`) replayed through its reader, and a few hundred seeded
//! mutations (bit flips, byte overwrites, truncations, extreme header fields) of small valid
//! files, each within a time budget. A reader must return `Ok` or an error; a panic or a hang
//! fails the test (an allocation beyond the machine would abort it). See docs/reliability.md.

#[path = "../fuzz/harness.rs"]
mod harness;

use crate::util::repo_path;
use harness::Target;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Longest a reader may take on one input. Readers finish the inputs here in milliseconds;
/// the budget only has to separate "slow on a loaded machine" from "never".
const BUDGET: Duration = Duration::from_secs(5);

/// What went wrong with one input.
enum Bad {
    Panic(String),
    Hang,
}

impl std::fmt::Debug for Bad {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Bad::Panic(m) => write!(f, "panic: {m}"),
            Bad::Hang => write!(f, "no answer within {BUDGET:?}"),
        }
    }
}

/// Runs `target` on `data` in a thread (with its own scratch folder) and waits at most
/// [`BUDGET`]. `Ok` holds the reader's own result.
fn run_bounded(target: Target, data: Vec<u8>) -> Result<Result<(), String>, Bad> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let dir = tempfile::tempdir().expect("a scratch folder");
        let r = std::panic::catch_unwind(AssertUnwindSafe(|| target.run(&data, dir.path())));
        let _ = tx.send(r.map_err(|p| {
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "(no message)".into())
        }));
    });
    match rx.recv_timeout(BUDGET) {
        Ok(Ok(r)) => Ok(r),
        Ok(Err(m)) => Err(Bad::Panic(m)),
        Err(_) => Err(Bad::Hang),
    }
}

/// The files of `dir`, sorted, or none when it does not exist.
fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.is_file());
    v.sort();
    v
}

/// An error must be one line that says what is wrong. Exceptions: a pipeline error shows the
/// YAML line it points at, and a DICOM folder with several series lists them, one indented line
/// each, after its one-line message.
fn assert_clear(target: Target, what: &str, e: &str) {
    assert!(
        !e.trim().is_empty(),
        "{}: {what}: empty error",
        target.name()
    );
    let one_line = match target {
        Target::PipelineYaml => true,
        Target::Dicom => e.lines().skip(1).all(|l| l.starts_with("  ")),
        _ => !e.contains('\n'),
    };
    assert!(
        one_line,
        "{}: {what}: error spans lines: {e}",
        target.name()
    );
}

#[test]
fn committed_corpus_and_regressions_replay_cleanly() {
    let mut failures = Vec::new();
    let mut counts = Vec::new();
    for target in Target::ALL {
        let mut n = 0;
        for sub in ["fuzz/corpus", "fuzz/regressions"] {
            for path in files(&repo_path(&format!("{sub}/{}", target.name()))) {
                let data = std::fs::read(&path).unwrap();
                n += 1;
                match run_bounded(target, data) {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => assert_clear(target, &path.display().to_string(), &e),
                    Err(bad) => failures.push(format!("{}: {bad:?}", path.display())),
                }
            }
        }
        counts.push((target.name(), n));
    }
    assert!(failures.is_empty(), "{failures:#?}");
    // Every target has a committed corpus.
    for (name, n) in &counts {
        assert!(*n > 0, "no corpus for fuzz target {name}");
    }
}

/// Small valid inputs of each target (the harness's layout), from tests/data or written here.
fn seeds() -> Vec<(Target, &'static str, Vec<u8>)> {
    let data = |rel: &str| std::fs::read(repo_path(rel)).unwrap();
    let gunzip = |bytes: &[u8]| {
        let mut out = Vec::new();
        std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(bytes), &mut out).unwrap();
        out
    };
    let standard_gz = data("tests/data/volumes/standard.nii.gz");
    let standard = gunzip(&standard_gz);
    let tetra = medsurf::mesh::TriMesh::new(
        vec![
            nalgebra::Point3::new(0.0, 0.0, 0.0),
            nalgebra::Point3::new(1.0, 0.0, 0.0),
            nalgebra::Point3::new(0.0, 1.0, 0.0),
            nalgebra::Point3::new(0.0, 0.0, 1.0),
        ],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
    .unwrap();
    let encode = |name: &str, ascii: bool| {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(name);
        let o = medsurf::mesh::io::WriteOptions {
            ascii,
            comments: vec!["SPACE=RAS".into()],
            ..Default::default()
        };
        medsurf::mesh::io::write_mesh(&p, &tetra, &o).unwrap();
        std::fs::read(p).unwrap()
    };
    let mut gz_mode1 = vec![1u8];
    gz_mode1.extend_from_slice(&standard_gz);
    let mut gz_mode0 = vec![0u8];
    gz_mode0.extend_from_slice(&standard);
    let mhd = std::fs::read_to_string(repo_path("tests/data/formats/sphere_f32.mhd"))
        .unwrap()
        .replace("sphere_f32.raw", "x.raw");
    let nhdr = std::fs::read_to_string(repo_path("tests/data/formats/sphere_las_detached.nhdr"))
        .unwrap()
        .replace("sphere_las_detached.raw", "x.raw");
    vec![
        (Target::Nifti, "standard.nii", standard.clone()),
        (Target::NiftiGz, "standard.nii.gz as a file", gz_mode1),
        (Target::NiftiGz, "standard.nii deflated", gz_mode0),
        (
            Target::MetaImage,
            "sphere_i16.mha",
            harness::join_detached(&data("tests/data/formats/sphere_i16.mha"), b""),
        ),
        (
            Target::MetaImage,
            "sphere_f32.mhd + raw",
            harness::join_detached(
                mhd.as_bytes(),
                &data("tests/data/formats/sphere_f32.raw")[..],
            ),
        ),
        (
            Target::Nrrd,
            "sphere_ras_gzip.nrrd",
            harness::join_detached(&data("tests/data/formats/sphere_ras_gzip.nrrd"), b""),
        ),
        (
            Target::Nrrd,
            "sphere_las_detached.nhdr + raw",
            harness::join_detached(
                nhdr.as_bytes(),
                &data("tests/data/formats/sphere_las_detached.raw"),
            ),
        ),
        (
            Target::Dicom,
            "s12 series (3 slices)",
            harness::join_series(
                false,
                &[
                    &data("tests/data/formats/dicom/s12/IM0003.dcm"),
                    &data("tests/data/formats/dicom/s12/IM0010.dcm"),
                    &data("tests/data/formats/dicom/s12/IM0017.dcm"),
                ],
            ),
        ),
        (
            Target::Dicom,
            "oblique_rle slice by file",
            harness::join_series(
                true,
                &[&data("tests/data/formats/dicom/oblique_rle/IM0003.dcm")],
            ),
        ),
        (Target::Ply, "tetra binary", encode("t.ply", false)),
        (Target::Ply, "tetra ascii", encode("t.ply", true)),
        (Target::Obj, "tetra", encode("t.obj", false)),
        (Target::Off, "tetra", encode("t.off", false)),
        (Target::Stl, "tetra binary", encode("t.stl", false)),
        (
            Target::PipelineYaml,
            "mri_brain.yaml",
            data("pipelines/mri_brain.yaml"),
        ),
    ]
}

/// One seeded mutation of `data`.
fn mutate(data: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut d = data.to_vec();
    if d.is_empty() {
        return d;
    }
    match rng.random_range(0..6) {
        // a few bit flips
        0 => {
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..d.len());
                d[i] ^= 1 << rng.random_range(0..8);
            }
        }
        // truncation
        1 => d.truncate(rng.random_range(0..d.len())),
        // an extreme value written over 1, 2, 4 or 8 bytes (counts, dims, offsets)
        2 => {
            let w = [1usize, 2, 4, 8][rng.random_range(0..4)];
            if d.len() > w {
                let i = rng.random_range(0..d.len() - w);
                let v: u64 = [0, 1, u64::MAX, i64::MAX as u64, 1 << 31, 0x8000, 0xff]
                    [rng.random_range(0..7)];
                d[i..i + w].copy_from_slice(&v.to_le_bytes()[..w]);
            }
        }
        // a number in a text header replaced by a huge one
        3 => {
            let digits: Vec<usize> = (0..d.len()).filter(|&i| d[i].is_ascii_digit()).collect();
            if !digits.is_empty() {
                let i = digits[rng.random_range(0..digits.len())];
                let big: &[u8] =
                    [&b"99999999999999"[..], b"4294967296", b"-1", b"0"][rng.random_range(0..4)];
                d.splice(i..i + 1, big.iter().copied());
            }
        }
        // a block duplicated or removed
        4 => {
            let i = rng.random_range(0..d.len());
            let j = (i + rng.random_range(1..64)).min(d.len());
            if rng.random_bool(0.5) {
                let block = d[i..j].to_vec();
                d.splice(i..i, block);
            } else {
                d.drain(i..j);
            }
        }
        // random bytes appended or overwritten
        _ => {
            let i = rng.random_range(0..d.len());
            for k in i..(i + rng.random_range(1..16)).min(d.len()) {
                d[k] = rng.random();
            }
        }
    }
    d
}

#[test]
fn seeded_mutations_of_small_files_fail_cleanly() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let seeds = seeds();
    let per_seed = 30;
    let mut failures = Vec::new();
    let mut errors = 0;
    let t0 = Instant::now();
    for (target, name, data) in &seeds {
        // The seed itself is valid.
        match run_bounded(*target, data.clone()) {
            Ok(Ok(())) => {}
            other => panic!("seed {name} ({}) does not read: {other:?}", target.name()),
        }
        for case in 0..per_seed {
            let m = mutate(data, &mut rng);
            match run_bounded(*target, m.clone()) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => {
                    errors += 1;
                    assert_clear(*target, name, &e);
                }
                Err(bad) => {
                    let dump = std::env::temp_dir()
                        .join(format!("medsurf-mutation-{}-{case}", target.name()));
                    let _ = std::fs::File::create(&dump).and_then(|mut f| f.write_all(&m));
                    failures.push(format!(
                        "{name} case {case}: {bad:?} (input in {})",
                        dump.display()
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    let cases = seeds.len() * per_seed;
    assert!(cases >= 300, "{cases} cases");
    // Most mutations must be caught as errors (a mutation test that never hits an error
    // tests nothing).
    assert!(
        errors * 2 > cases,
        "only {errors} of {cases} mutations were errors"
    );
    eprintln!(
        "{cases} mutations, {errors} errors, no panic or hang, {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

/// What the `dicom` fuzzer found (fuzz/regressions/dicom/), each a clear error now:
/// `declared_length_*` declare a value of gigabytes in a file of kilobytes (dicom-rs allocated
/// and zeroed it: out of memory), `rle_short_segment_*` are RLE fragments whose segments decode
/// to fewer bytes than the image needs (dicom-rs 0.10 indexed out of bounds: a panic; one of
/// them also has an item longer than the file, which the length check refuses first).
#[test]
fn dicom_fuzz_findings_are_clear_errors() {
    let dir = repo_path("fuzz/regressions/dicom");
    let mut seen = [0, 0];
    for path in files(&dir) {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let rle = if name.starts_with("declared_length_") {
            false
        } else if name.starts_with("rle_") {
            true
        } else {
            continue;
        };
        let data = std::fs::read(&path).unwrap();
        match run_bounded(Target::Dicom, data) {
            Ok(Err(e)) => {
                let k = if e.contains("RLE fragment") && e.contains("decodes to") {
                    1
                } else {
                    0
                };
                assert!(k == 1 || e.contains("declares a value of"), "{name}: {e}");
                assert!(rle || k == 0, "{name}: {e}");
                seen[k] += 1;
                assert!(e.contains("IM"), "{name}: the error names the file: {e}");
                assert_clear(Target::Dicom, &name, &e);
            }
            other => panic!("{name}: {other:?}"),
        }
    }
    assert!(seen[0] > 0 && seen[1] > 0, "{seen:?}");
}
