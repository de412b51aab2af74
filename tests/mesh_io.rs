//! Mesh readers and writers: bundled files, round trips, hand-written edge cases, bad input.

use crate::util::{Dir, repo_path};
use medsurf::TriMesh;
use medsurf::mesh::io::{
    MeshFormat, MeshIoError, PositionPrecision, WriteOptions, parse_mesh, read_mesh,
    read_ply_comments, write_mesh,
};
use medsurf::mesh::{Topology, shapes, signed_volume};
use nalgebra::{Point3, Vector3};
use std::path::Path;

fn mesh_data(name: &str) -> std::path::PathBuf {
    repo_path(&format!("tests/data/meshes/{name}"))
}

fn report(m: &TriMesh) -> medsurf::mesh::ValidationReport {
    Topology::build(m).validate(m)
}

fn parse_str(s: &str, ext: &str) -> Result<TriMesh, MeshIoError> {
    let name = format!("mem.{ext}");
    let format = MeshFormat::from_path(Path::new(&name)).unwrap();
    parse_mesh(s.as_bytes(), format, Path::new(&name))
}

#[test]
fn bundled_meshes_read_with_documented_counts() {
    let s = read_mesh(mesh_data("sphere.ply")).unwrap();
    assert_eq!((s.n_vertices(), s.n_faces()), (422, 840));
    assert!(report(&s).is_watertight());

    let n = read_mesh(mesh_data("nut.ply")).unwrap();
    assert_eq!(n.n_faces(), 1046);
    assert_eq!(report(&n).genus(), Some(1));

    let a = read_mesh(mesh_data("airplane.ply")).unwrap();
    assert_eq!((a.n_vertices(), a.n_faces()), (1335, 2452));
    let r = report(&a);
    assert!(!r.is_closed());
    assert_eq!(r.non_manifold_edges, 1);
    // tests/data/README.md says 8 components (edge-connected, as VTK counts); medsurf joins
    // components through shared vertices, so two of them touch at a vertex.
    assert!((7..=8).contains(&r.components));

    let ss = read_mesh(mesh_data("sharpsphere.obj")).unwrap();
    assert_eq!((ss.n_vertices(), ss.n_faces()), (10443, 20882));
    let r = report(&ss);
    assert!(r.is_watertight());
    assert_eq!(r.genus(), Some(0));
    assert!((signed_volume(&ss) - 3571.01).abs() < 0.01);

    for f in ["fandisk.off", "fandisk_noisy0.1.off"] {
        let m = read_mesh(mesh_data(f)).unwrap();
        assert_eq!((m.n_vertices(), m.n_faces()), (6475, 12946));
        assert_eq!(report(&m).genus(), Some(0));
    }
}

fn odd_mesh() -> TriMesh {
    // Coordinates that need all 17 significant digits, tiny and huge magnitudes.
    let mut m = shapes::icosphere(2, 1.0);
    for (i, p) in m.positions_mut().iter_mut().enumerate() {
        p.x += 1e-13 * i as f64 + 0.1;
        p.y *= std::f64::consts::PI;
        p.z = p.z * 1e7 + 1.0 / 3.0;
    }
    m
}

fn assert_bit_exact(a: &TriMesh, b: &TriMesh) {
    assert_eq!(a.faces(), b.faces());
    assert_eq!(a.n_vertices(), b.n_vertices());
    for (p, q) in a.positions().iter().zip(b.positions()) {
        for k in 0..3 {
            assert_eq!(p[k].to_bits(), q[k].to_bits(), "{p} vs {q}");
        }
    }
}

#[test]
fn every_writer_round_trips() {
    let dir = Dir::new("io-roundtrip");
    let m = odd_mesh();
    for (name, ascii) in [
        ("a.ply", false),
        ("b.ply", true),
        ("c.obj", false),
        ("d.off", false),
        ("E.PLY", false),
    ] {
        let path = dir.join(name);
        let opts = WriteOptions {
            ascii,
            ..Default::default()
        };
        write_mesh(&path, &m, &opts).unwrap();
        let back = read_mesh(&path).unwrap();
        assert_bit_exact(&m, &back);
    }
    // float32 PLY: positions rounded to f32 exactly.
    for ascii in [false, true] {
        let path = dir.join("f.ply");
        let opts = WriteOptions {
            ascii,
            precision: PositionPrecision::Float32,
            ..Default::default()
        };
        write_mesh(&path, &m, &opts).unwrap();
        let back = read_mesh(&path).unwrap();
        assert_eq!(back.faces(), m.faces());
        for (p, q) in m.positions().iter().zip(back.positions()) {
            for k in 0..3 {
                assert_eq!(p[k] as f32 as f64, q[k]);
            }
        }
    }
    // STL: f32 positions, welded back to the same vertex count and a closed mesh.
    let path = dir.join("g.stl");
    write_mesh(&path, &m, &WriteOptions::default()).unwrap();
    assert_eq!(
        std::fs::metadata(&path).unwrap().len(),
        84 + 50 * m.n_faces() as u64
    );
    let back = read_mesh(&path).unwrap();
    assert_eq!(back.n_vertices(), m.n_vertices());
    assert_eq!(back.n_faces(), m.n_faces());
    assert!(report(&back).is_watertight());
    assert!((signed_volume(&back) / signed_volume(&m) - 1.0).abs() < 1e-5);
}

#[test]
fn ply_comments_normals_colours() {
    let dir = Dir::new("io-ply-extra");
    let m = shapes::cube(2.0);
    let normals: Vec<Vector3<f64>> = medsurf::mesh::vertex_normals(&m);
    let colors: Vec<[u8; 3]> = (0..m.n_vertices()).map(|i| [i as u8, 2, 255]).collect();
    for ascii in [false, true] {
        let path = dir.join("x.ply");
        let opts = WriteOptions {
            ascii,
            comments: vec!["SPACE=RAS".into(), "made by a test".into()],
            normals: Some(normals.clone()),
            colors: Some(colors.clone()),
            ..Default::default()
        };
        write_mesh(&path, &m, &opts).unwrap();
        assert_eq!(
            read_ply_comments(&path).unwrap(),
            vec!["SPACE=RAS".to_string(), "made by a test".to_string()]
        );
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("property float nx\n"));
        assert!(text.contains("property uchar red\n"));
        assert_bit_exact(&m, &read_mesh(&path).unwrap());
    }
    // Wrong number of normals: an error, and no file.
    let bad = dir.join("bad.ply");
    let opts = WriteOptions {
        normals: Some(vec![Vector3::x(); 3]),
        ..Default::default()
    };
    let e = write_mesh(&bad, &m, &opts).unwrap_err();
    assert!(e.to_string().contains("bad.ply"), "{e}");
    assert!(!bad.exists());
    let opts = WriteOptions::with_comments(["two\nlines"]);
    assert!(write_mesh(&bad, &m, &opts).is_err());
    assert!(!bad.exists());
}

#[test]
fn failed_write_leaves_no_file() {
    let dir = Dir::new("io-failwrite");
    let m = shapes::cube(1.0);
    let out = dir.join("no/such/dir/x.ply");
    let e = write_mesh(&out, &m, &WriteOptions::default()).unwrap_err();
    assert!(matches!(e, MeshIoError::Io { .. }));
    assert!(e.to_string().contains("x.ply"));
    let e = write_mesh(dir.join("x.vtk"), &m, &WriteOptions::default()).unwrap_err();
    assert!(e.to_string().contains(".ply, .obj, .off, .stl"), "{e}");
    assert!(dir.listing().is_empty());
}

#[test]
fn big_endian_and_typed_ply() {
    // Hand-written binary big-endian PLY: double x, int16 y, uchar z, an extra property,
    // an extra element, ushort face list with vertex_index, and a quad.
    let mut b = Vec::new();
    b.extend_from_slice(
        b"ply\nformat binary_big_endian 1.0\ncomment hello\nelement vertex 4\n\
property double x\nproperty short y\nproperty uchar z\nproperty float confidence\n\
element edge 1\nproperty int vertex1\nproperty int vertex2\n\
element face 2\nproperty list uchar ushort vertex_index\nend_header\n",
    );
    let verts = [(0.5f64, 0i16, 0u8), (1.0, 0, 0), (1.0, -3, 0), (0.0, 1, 7)];
    for (x, y, z) in verts {
        b.extend_from_slice(&x.to_be_bytes());
        b.extend_from_slice(&y.to_be_bytes());
        b.push(z);
        b.extend_from_slice(&1.5f32.to_be_bytes());
    }
    b.extend_from_slice(&0i32.to_be_bytes());
    b.extend_from_slice(&1i32.to_be_bytes());
    b.push(3);
    for i in [0u16, 1, 2] {
        b.extend_from_slice(&i.to_be_bytes());
    }
    b.push(4);
    for i in [0u16, 1, 2, 3] {
        b.extend_from_slice(&i.to_be_bytes());
    }
    let m = parse_mesh(&b, MeshFormat::Ply, Path::new("be.ply")).unwrap();
    assert_eq!(m.n_vertices(), 4);
    assert_eq!(m.positions()[2], Point3::new(1.0, -3.0, 0.0));
    assert_eq!(m.positions()[3], Point3::new(0.0, 1.0, 7.0));
    assert_eq!(m.faces(), &[[0, 1, 2], [0, 1, 2], [0, 2, 3]]);
    // Truncated by one byte: an error naming the file.
    let e = parse_mesh(&b[..b.len() - 1], MeshFormat::Ply, Path::new("be.ply")).unwrap_err();
    assert!(e.to_string().starts_with("be.ply: "), "{e}");
}

#[test]
fn obj_index_forms() {
    let src = "# test\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\nv 0 1 0 0.5 0.5 0.5\n\
vt 0 0\nvn 0 0 1\ng grp\nusemtl m\ns off\nf 1/1/1 2/1/1 3/1/1\nf -4//1 -2//1 -1//1\nf 1/1 2/1 3/1 4/1\n";
    let m = parse_str(src, "obj").unwrap();
    assert_eq!(m.n_vertices(), 4);
    assert_eq!(m.faces(), &[[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.positions()[2], Point3::new(1.0, 1.0, 0.0));
}

#[test]
fn off_variants() {
    let src = "# leading comment\nCOFF\n# counts next\n4 2 0\n0 0 0 255 0 0 255\n1 0 0 255 0 0 255\n\n\
1 1 0 1 2 3 4 # trailing\n0 1 0 1 2 3 4\n3 0 1 2 255 0 0\n3 0 2 3\n";
    let m = parse_str(src, "off").unwrap();
    assert_eq!(m.faces(), &[[0, 1, 2], [0, 2, 3]]);
    let same_line = "OFF 3 1 3\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    assert_eq!(parse_str(same_line, "off").unwrap().n_faces(), 1);
    let quad = "OFF\n4 1 4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
    assert_eq!(
        parse_str(quad, "off").unwrap().faces(),
        &[[0, 1, 2], [0, 2, 3]]
    );
}

fn stl_ascii_of(m: &TriMesh) -> String {
    let mut s = String::from("solid test\n");
    for f in 0..m.n_faces() {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for p in m.triangle(f) {
            s += &format!("      vertex {} {} {}\n", p.x, p.y, p.z);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + "endsolid test\n"
}

#[test]
fn stl_ascii_and_binary_weld_closed() {
    let m = shapes::torus(2.0, 0.5, 16, 8);
    let a = parse_str(&stl_ascii_of(&m), "stl").unwrap();
    assert_eq!(a.n_vertices(), m.n_vertices());
    for f in 0..m.n_faces() {
        assert_eq!(a.triangle(f), m.triangle(f));
    }
    let r = report(&a);
    assert!(r.is_watertight());
    assert_eq!(r.genus(), Some(1));
    // Binary whose header starts with "solid": detected by size, not by prefix.
    let dir = Dir::new("io-stl");
    let p = dir.join("b.stl");
    write_mesh(&p, &m, &WriteOptions::default()).unwrap();
    let mut bytes = std::fs::read(&p).unwrap();
    bytes[..5].copy_from_slice(b"solid");
    let b = parse_mesh(&bytes, MeshFormat::Stl, Path::new("b.stl")).unwrap();
    assert!(report(&b).is_watertight());
    assert_eq!(b.n_vertices(), m.n_vertices());
    // Same content gives the same numbering twice (deterministic weld).
    let b2 = parse_mesh(&bytes, MeshFormat::Stl, Path::new("b.stl")).unwrap();
    assert_eq!(b, b2);
}

#[test]
fn bad_inputs_name_the_file_and_problem() {
    let cases: &[(&str, &str, &str)] = &[
        ("obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\n", "line 3"),
        ("obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "at least 3"),
        ("obj", "v 0 nan 0\n", "line 1"),
        ("obj", "v 0 inf 0\n", "non-finite"),
        ("obj", "v 0 0\n", "needs 3"),
        ("obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "index 0"),
        ("obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", "line 4"),
        (
            "obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 x 2\n",
            "invalid face index",
        ),
        ("off", "OFF\n3 1 0\n0 0 0\n1 0 0\n", "end of file"),
        (
            "off",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
            "line 6",
        ),
        ("off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n", "lists 2"),
        (
            "off",
            "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
            "at least 3",
        ),
        (
            "off",
            "OFF\n3 1 0\n0 0 0\n1 NaN 0\n0 1 0\n3 0 1 2\n",
            "line 4",
        ),
        ("off", "OFF\nx 1 0\n", "invalid vertex count"),
        ("off", "4OFF\n1 0 0\n", "unsupported"),
        ("off", "", "end of file"),
        (
            "ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n",
            "vertex 5",
        ),
        (
            "ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
            "face",
        ),
        (
            "ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n",
            "line 11",
        ),
        (
            "ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
            "at least 3",
        ),
        (
            "ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
            "invalid vertex index -1",
        ),
        (
            "ply",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
            "no property 'z'",
        ),
        ("ply", "not a ply\n", "header"),
        (
            "ply",
            "ply\nformat binary_little_endian 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0",
            "vertex",
        ),
        (
            "off",
            "OFF\n4000000000 99999999999 0\n0 0 0\n",
            "end of file",
        ),
        ("off", "OFF\n99999999999 1 0\n", "32-bit"),
        (
            "stl",
            "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\nendsolid\n",
            "at least 3",
        ),
        (
            "stl",
            "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n",
            "truncated",
        ),
        (
            "stl",
            "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 inf 0\n",
            "line 5",
        ),
        ("stl", "hello", "not an STL"),
    ];
    for (ext, src, needle) in cases {
        let e = parse_str(src, ext).expect_err(src).to_string();
        assert!(e.starts_with(&format!("mem.{ext}: ")), "{e}");
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
    }
    // Binary STL with a wrong triangle count.
    let mut b = vec![0u8; 84 + 50 * 2];
    b[80] = 3;
    let e = parse_mesh(&b, MeshFormat::Stl, Path::new("t.stl")).unwrap_err();
    assert!(
        e.to_string().contains("t.stl") && e.to_string().contains("declares 3"),
        "{e}"
    );
    // Unknown and missing extensions, missing file.
    let e = read_mesh("mesh.vtk").unwrap_err().to_string();
    assert!(
        e.contains("mesh.vtk") && e.contains(".ply, .obj, .off, .stl"),
        "{e}"
    );
    assert!(
        read_mesh("noext")
            .unwrap_err()
            .to_string()
            .contains("no extension")
    );
    let e = read_mesh("/nonexistent/x.ply").unwrap_err().to_string();
    assert!(e.contains("/nonexistent/x.ply"), "{e}");
}

/// A tiny xorshift, so the test needs no RNG setup and is reproducible.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

#[test]
fn truncations_and_byte_flips_never_panic() {
    let m = shapes::icosphere(1, 1.0);
    let mut inputs: Vec<(MeshFormat, Vec<u8>)> = Vec::new();
    let dir = Dir::new("io-fuzz");
    for (name, ascii) in [
        ("a.ply", false),
        ("b.ply", true),
        ("c.obj", false),
        ("d.off", false),
        ("e.stl", false),
    ] {
        let p = dir.join(name);
        write_mesh(
            &p,
            &m,
            &WriteOptions {
                ascii,
                ..Default::default()
            },
        )
        .unwrap();
        inputs.push((
            MeshFormat::from_path(&p).unwrap(),
            std::fs::read(&p).unwrap(),
        ));
    }
    inputs.push((MeshFormat::Stl, stl_ascii_of(&m).into_bytes()));
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut errors = 0;
    for (format, bytes) in &inputs {
        let path = Path::new("fuzz");
        for _ in 0..150 {
            let cut = rng.below(bytes.len());
            if parse_mesh(&bytes[..cut], *format, path).is_err() {
                errors += 1;
            }
            let mut flipped = bytes.clone();
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(flipped.len());
                flipped[i] ^= 1 << rng.below(8);
            }
            let _ = parse_mesh(&flipped, *format, path);
            let mut junk = bytes.clone();
            let i = rng.below(junk.len());
            junk[i] = (rng.next() & 0xff) as u8;
            let _ = parse_mesh(&junk, *format, path);
        }
    }
    // Most truncations must be detected (the rest cut inside trailing whitespace).
    assert!(errors > 600, "only {errors} of 900 truncations were errors");
}

/// Parses `bytes` as PLY in a thread and gives up after 10 s (a hang fails the test instead
/// of stopping the suite).
fn parse_ply_bounded(bytes: Vec<u8>) -> (Result<TriMesh, String>, std::time::Duration) {
    let (tx, rx) = std::sync::mpsc::channel();
    let t0 = std::time::Instant::now();
    std::thread::spawn(move || {
        let r =
            parse_mesh(&bytes, MeshFormat::Ply, Path::new("counts.ply")).map_err(|e| e.to_string());
        let _ = tx.send(r);
    });
    let r = rx
        .recv_timeout(std::time::Duration::from_secs(10))
        .expect("the PLY reader hangs");
    (r, t0.elapsed())
}

/// A binary little-endian PLY of one triangle with `extra` header lines after the face
/// element, and `tail` bytes after the triangle.
fn one_triangle_ply(extra: &str, tail: &[u8]) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n{extra}end_header\n"
    )
    .into_bytes();
    for v in [[0f32, 0., 0.], [1., 0., 0.], [0., 1., 0.]] {
        for c in v {
            b.extend_from_slice(&c.to_le_bytes());
        }
    }
    b.push(3);
    for i in [0i32, 1, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b.extend_from_slice(tail);
    b
}

#[test]
fn ply_element_without_properties_and_a_huge_count_is_skipped_at_once() {
    // Issue 14: `element junk 100000000000000` with no property looped 1e14 times.
    let (r, t) = parse_ply_bounded(one_triangle_ply("element junk 100000000000000\n", b""));
    let m = r.unwrap();
    assert_eq!((m.n_vertices(), m.n_faces()), (3, 1));
    assert!(t.as_secs_f64() < 2.0, "took {t:?}");
    // Before the vertices too, and in big-endian.
    let text = "ply\nformat binary_big_endian 1.0\nelement nothing 18446744073709551615\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    let mut b = text.as_bytes().to_vec();
    for _ in 0..9 {
        b.extend_from_slice(&1f32.to_be_bytes());
    }
    let (r, t) = parse_ply_bounded(b);
    assert_eq!(r.unwrap().n_vertices(), 3);
    assert!(t.as_secs_f64() < 2.0, "took {t:?}");
}

#[test]
fn ply_counts_beyond_the_file_size_are_refused_before_reading() {
    // Binary: a vertex count the 36 bytes of data cannot hold.
    let b = one_triangle_ply("", b"");
    let text =
        String::from_utf8_lossy(&b).replace("element vertex 3", "element vertex 100000000000000");
    let head_len = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let mut bytes = text.as_bytes()[..text.find("end_header\n").unwrap() + 11].to_vec();
    bytes.extend_from_slice(&b[head_len..]);
    let (r, t) = parse_ply_bounded(bytes);
    let e = r.unwrap_err();
    assert!(t.as_secs_f64() < 2.0, "took {t:?}");
    assert!(e.contains("counts.ply"), "{e}");
    assert!(
        e.contains("100000000000000 'vertex' x 12") && e.contains("only 49 follow the header"),
        "{e}"
    );
    // A face count that leaves fewer than 1 + 3 x 4 bytes per face.
    let bytes = String::from_utf8_lossy(&one_triangle_ply("", b""))
        .replace("element face 1", "element face 2")
        .into_bytes();
    // (the replacement keeps the byte length, so the binary part is intact)
    let (r, _) = parse_ply_bounded(bytes);
    let e = r.unwrap_err();
    assert!(
        e.contains("2 'face' x 13") && e.contains("at least 3 vertex indices"),
        "{e}"
    );
    // An extra element with properties and too large a count, after the faces.
    let (r, _) = parse_ply_bounded(one_triangle_ply(
        "element material 4000000000\nproperty uchar red\n",
        &[7, 8],
    ));
    let e = r.unwrap_err();
    assert!(e.contains("4000000000 'material' x 1"), "{e}");
    // ASCII: a face count far beyond the lines in the file.
    let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 99999999999\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    let (r, t) = parse_ply_bounded(ascii.as_bytes().to_vec());
    let e = r.unwrap_err();
    assert!(e.contains("99999999999 'face' x 8"), "{e}");
    assert!(t.as_secs_f64() < 2.0, "took {t:?}");
    // Exactly enough bytes still reads (the check is not off by one), with and without the
    // last line break of an ASCII file.
    let (r, _) = parse_ply_bounded(one_triangle_ply(
        "element material 2\nproperty uchar red\n",
        &[7, 8],
    ));
    assert_eq!(r.unwrap().n_faces(), 1);
    let exact = ascii.replace("99999999999", "1");
    let (r, _) = parse_ply_bounded(exact.trim_end().as_bytes().to_vec());
    assert_eq!(r.unwrap().n_faces(), 1);
}
