//! Rendering: image sizes, silhouettes, exact normal-map colours, uniform curvature colour,
//! deterministic bytes and clear errors (library and `medsurf render` / `colorize`).

use medsurf::TriMesh;
use medsurf::mesh::shapes;
use medsurf::render::{
    self, Camera, FIT_MARGIN, Mode, Projection, RenderError, RenderOptions, RgbImage, colormap,
};

fn opts(modes: &[Mode], w: u32, h: u32) -> RenderOptions {
    RenderOptions {
        modes: modes.to_vec(),
        width: w,
        height: h,
        ..Default::default()
    }
}

fn decode_png(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn count(img: &RgbImage, pred: impl Fn([u8; 3]) -> bool) -> usize {
    img.data()
        .chunks(3)
        .filter(|p| pred([p[0], p[1], p[2]]))
        .count()
}

const WHITE: [u8; 3] = [255, 255, 255];

#[test]
fn image_and_sheet_sizes() {
    let s = shapes::icosphere(3, 1.0);
    let c = shapes::cube(1.0);
    let one = render::render(&[&s], &opts(&[Mode::Flat], 64, 48)).unwrap();
    assert_eq!((one.width(), one.height()), (64, 48));
    let sheet = render::render(
        &[&s, &c],
        &opts(&[Mode::Flat, Mode::Curvature, Mode::Normals], 50, 40),
    )
    .unwrap();
    assert_eq!((sheet.width(), sheet.height()), (100, 120));
    let (w, h, data) = decode_png(&sheet.encode_png().unwrap());
    assert_eq!((w, h), (100, 120));
    assert_eq!(data, sheet.data());
    // A one-pixel image works too.
    let tiny = render::render(&[&s], &opts(&[Mode::Normals], 1, 1)).unwrap();
    assert_eq!(tiny.data().len(), 3);
}

#[test]
fn sphere_silhouette_has_the_disc_area() {
    let r = 1.5;
    let m = shapes::icosphere(5, r);
    let (w, h) = (320u32, 240u32);
    let o = RenderOptions {
        supersample: 4,
        ..opts(&[Mode::Flat], w, h)
    };
    let img = render::render(&[&m], &o).unwrap();
    let cam = Camera::fit(
        &[&m],
        o.view,
        Projection::Orthographic,
        o.fov_deg,
        (0.0, 0.0, w as f64, h as f64),
        FIT_MARGIN,
    )
    .unwrap();
    let rp = r * cam.pixels_per_unit();
    // The sphere fills the height less the margins.
    assert!(
        (2.0 * rp / (h as f64 * (1.0 - 2.0 * FIT_MARGIN)) - 1.0).abs() < 0.01,
        "{rp}"
    );
    // Coverage: fully covered pixels count 1, edge pixels by how far they are from white
    // (the silhouette is dark-ish only where the surface faces away from the light, so count
    // any non-white pixel: the error is at most the half-perimeter in pixels).
    let covered = count(&img, |p| p != WHITE) as f64;
    let disc = std::f64::consts::PI * rp * rp;
    let edge = std::f64::consts::PI * rp; // half the perimeter
    assert!(
        covered > disc - edge && covered < disc + edge,
        "{covered} vs {disc} +- {edge}"
    );
    assert!((covered / disc - 1.0).abs() < 0.01, "{covered} vs {disc}");
    // Nothing is drawn outside the disc (plus a pixel of anti-aliasing).
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    for y in 0..h {
        for x in 0..w {
            let d = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)).sqrt();
            if d > rp + 1.5 {
                assert_eq!(img.pixel(x, y), WHITE, "pixel {x},{y} at distance {d}");
            }
            if d < rp - 1.5 {
                assert_ne!(img.pixel(x, y), WHITE, "pixel {x},{y} at distance {d}");
            }
        }
    }
}

#[test]
fn cube_normal_map_shows_exactly_the_face_colours() {
    let m = shapes::cube(1.0);
    let (az, el) = (30.0f64, 20.0f64);
    let o = RenderOptions {
        view: (az, el),
        ..opts(&[Mode::Normals], 300, 300)
    };
    let img = render::render(&[&m], &o).unwrap();
    // Seen from azimuth 30, elevation 20 the faces +x, -y and +z are visible.
    let px = [255, 128, 128];
    let ny = [128, 0, 128];
    let pz = [128, 128, 255];
    let n: Vec<usize> = [px, ny, pz]
        .iter()
        .map(|c| count(&img, |p| p == *c))
        .collect();
    let white = count(&img, |p| p == WHITE);
    let total = (300 * 300) as usize;
    let other = total - white - n.iter().sum::<usize>();
    // Only anti-aliased edge pixels have other colours.
    assert!(other < 4 * 300, "{other} mixed pixels");
    // Projected areas are proportional to n . d for d the direction towards the camera.
    let (a, e) = (az.to_radians(), el.to_radians());
    let d = [a.sin() * e.cos(), a.cos() * e.cos(), e.sin()];
    let sum: usize = n.iter().sum();
    for k in 0..3 {
        let want = d[k] / (d[0] + d[1] + d[2]);
        let got = n[k] as f64 / sum as f64;
        assert!((got - want).abs() < 0.01, "face {k}: {got} vs {want}");
    }
    // From the opposite side the other three faces show.
    let o = RenderOptions {
        view: (az + 180.0, -el),
        ..o
    };
    let img = render::render(&[&m], &o).unwrap();
    for c in [[0, 128, 128], [128, 255, 128], [128, 128, 0]] {
        assert!(count(&img, |p| p == c) > 5000, "{c:?}");
    }
    assert_eq!(count(&img, |p| p == px), 0);
}

#[test]
fn sphere_curvature_is_one_uniform_colour() {
    let r = 2.0;
    let m = shapes::icosphere(6, r);
    let range = (-2.0 / r, 2.0 / r);
    let o = RenderOptions {
        range: Some(range),
        colour_bar: false,
        ..opts(&[Mode::Curvature], 200, 200)
    };
    let img = render::render(&[&m], &o).unwrap();
    let want = colormap::map_value(1.0 / r, range);
    let (c, rad) = (100.0, 100.0 * (1.0 - 2.0 * FIT_MARGIN));
    // The cotangent curvature of the icosphere is 1/r within 0.3% except at the 12 vertices
    // of the original icosahedron (valence 5, +15%): leave their surroundings out.
    let cam = Camera::fit(
        &[&m],
        o.view,
        Projection::Orthographic,
        o.fov_deg,
        (0.0, 0.0, 200.0, 200.0),
        FIT_MARGIN,
    )
    .unwrap();
    let special: Vec<(f64, f64)> = m.positions()[..12]
        .iter()
        .map(|p| {
            let (x, y, _) = cam.project(p);
            (x, y)
        })
        .collect();
    let mut n = 0;
    for y in 0..200 {
        for x in 0..200 {
            let (fx, fy) = (x as f64 + 0.5, y as f64 + 0.5);
            let d = ((fx - c).powi(2) + (fy - c).powi(2)).sqrt();
            let near_special = special
                .iter()
                .any(|&(sx, sy)| (sx - fx).hypot(sy - fy) < 5.0);
            if d < rad - 3.0 && !near_special {
                let p = img.pixel(x, y);
                for k in 0..3 {
                    assert!(
                        (p[k] as i32 - want[k] as i32).abs() <= 2,
                        "{p:?} vs {want:?} at {x},{y}"
                    );
                }
                n += 1;
            }
        }
    }
    assert!(n > 20000);
    // With the automatic range the sphere is on the red (positive) side.
    let img = render::render(&[&m], &opts(&[Mode::Curvature], 100, 100)).unwrap();
    let p = img.pixel(50, 50);
    assert!(p[0] > p[2] + 50, "{p:?}");
}

#[test]
fn modes_differ_and_bytes_are_deterministic() {
    let m = shapes::torus(2.0, 0.6, 64, 32);
    let imgs: Vec<RgbImage> = [Mode::Flat, Mode::Curvature, Mode::Normals]
        .iter()
        .map(|&mode| render::render(&[&m], &opts(&[mode], 120, 90)).unwrap())
        .collect();
    assert_ne!(imgs[0], imgs[1]);
    assert_ne!(imgs[1], imgs[2]);
    assert_ne!(imgs[0], imgs[2]);
    // Flat is grey, the others are coloured.
    assert!(
        imgs[0]
            .data()
            .chunks(3)
            .all(|p| p[0] == p[1] && p[1] == p[2])
    );
    let o = opts(&[Mode::Flat, Mode::Curvature, Mode::Normals], 120, 90);
    let a = render::render(&[&m, &m], &o).unwrap().encode_png().unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| render::render(&[&m, &m], &o).unwrap().encode_png().unwrap());
    assert_eq!(a, b);
    // Perspective renders too, and differs from orthographic.
    let p = RenderOptions {
        projection: Projection::Perspective,
        ..opts(&[Mode::Flat], 120, 90)
    };
    let persp = render::render(&[&m], &p).unwrap();
    assert_ne!(persp, imgs[0]);
    assert!(count(&persp, |p| p != WHITE) > 3000);
}

#[test]
fn shared_camera_keeps_relative_sizes() {
    // A sphere of radius 1 next to one of radius 0.25: with the shared camera the small one
    // covers about 1/16 of the big one's pixels; fitted alone, it fills its panel alike.
    let big = shapes::icosphere(4, 1.0);
    let mut small = shapes::icosphere(4, 0.25);
    small.translate(nalgebra::Vector3::new(0.1, 0.0, 0.0));
    let o = opts(&[Mode::Normals], 100, 100);
    let img = render::render(&[&big, &small], &o).unwrap();
    let ink = |x0: u32| {
        let mut n = 0;
        for y in 0..100 {
            for x in x0..x0 + 99 {
                if img.pixel(x, y) != WHITE {
                    n += 1;
                }
            }
        }
        n as f64
    };
    let ratio = ink(100) / ink(0);
    assert!((ratio - 1.0 / 16.0).abs() < 0.02, "{ratio}");
    let o = RenderOptions {
        shared_camera: false,
        ..o
    };
    let each = render::render(&[&big, &small], &o).unwrap();
    let mut differ = 0;
    for y in 0..100 {
        for x in 0..99 {
            differ += ((each.pixel(x, y) == WHITE) != (each.pixel(x + 100, y) == WHITE)) as usize;
        }
    }
    // Same silhouette up to sub-pixel rounding on the outline.
    assert!(differ < 20, "{differ} pixels differ");
}

#[test]
fn back_faces_are_tinted_or_culled() {
    // An inside-out sphere shows its back faces (brown) unless they are culled.
    let mut m = shapes::icosphere(3, 1.0);
    m.flip_orientation();
    let img = render::render(&[&m], &opts(&[Mode::Flat], 80, 80)).unwrap();
    let p = img.pixel(40, 40);
    assert!(p[0] > p[2] + 30, "back face colour {p:?}");
    let o = RenderOptions {
        cull_back_faces: true,
        ..opts(&[Mode::Flat], 80, 80)
    };
    let img = render::render(&[&m], &o).unwrap();
    // Only the far half (its inner side faces the camera) is left: still covered, grey.
    let p = img.pixel(40, 40);
    assert!(p[0] == p[2] && p != WHITE, "{p:?}");
}

#[test]
fn impossible_inputs_give_clear_errors() {
    let s = shapes::icosphere(2, 1.0);
    for (w, h) in [(0, 10), (10, 0), (16385, 10), (10, 20000)] {
        let e = render::render(&[&s], &opts(&[Mode::Flat], w, h)).unwrap_err();
        assert!(matches!(e, RenderError::BadSize { .. }), "{e}");
        assert!(e.to_string().contains("16384"), "{e}");
    }
    let e = render::render(&[&s], &opts(&[Mode::Flat], 16384, 16384)).unwrap_err();
    assert!(matches!(e, RenderError::TooLarge { .. }), "{e}");
    assert!(e.to_string().contains("MiB"), "{e}");
    let e = render::render(&[], &opts(&[Mode::Flat], 10, 10)).unwrap_err();
    assert!(matches!(e, RenderError::NoMeshes), "{e}");
    let e = render::render(&[&s], &opts(&[], 10, 10)).unwrap_err();
    assert!(matches!(e, RenderError::NoModes), "{e}");
    let empty = TriMesh::default();
    let e = render::render_panels(&[("hollow", &empty)], &opts(&[Mode::Flat], 10, 10)).unwrap_err();
    assert!(e.to_string().contains("'hollow' has no faces"), "{e}");
    let o = RenderOptions {
        labels: vec!["a".into(), "b".into()],
        ..opts(&[Mode::Flat], 10, 10)
    };
    assert!(matches!(
        render::render(&[&s], &o),
        Err(RenderError::LabelCount {
            labels: 2,
            meshes: 1
        })
    ));
    for view in [(0.0, 91.0), (f64::NAN, 0.0)] {
        let o = RenderOptions {
            view,
            ..opts(&[Mode::Flat], 10, 10)
        };
        assert!(matches!(
            render::render(&[&s], &o),
            Err(RenderError::BadView { .. })
        ));
    }
    let o = RenderOptions {
        range: Some((1.0, 1.0)),
        ..opts(&[Mode::Curvature], 10, 10)
    };
    assert!(matches!(
        render::render(&[&s], &o),
        Err(RenderError::BadRange { .. })
    ));
    let o = RenderOptions {
        supersample: 0,
        ..opts(&[Mode::Flat], 10, 10)
    };
    assert!(matches!(
        render::render(&[&s], &o),
        Err(RenderError::BadSupersample(0))
    ));
    let img = render::render(&[&s], &opts(&[Mode::Flat], 10, 10)).unwrap();
    let bad = std::path::Path::new("/nonexistent-dir-medsurf/x.png");
    let e = img.write_png(bad).unwrap_err();
    assert!(
        e.to_string().contains("/nonexistent-dir-medsurf/x.png"),
        "{e}"
    );
}

#[test]
fn vertex_colours_by_curvature_and_normals() {
    let m = shapes::icosphere(4, 1.0);
    let vc = render::vertex_colours(&m, render::ColourBy::Curvature, None).unwrap();
    let (c, range) = (vc.colours, vc.range);
    assert_eq!(c.len(), m.n_vertices());
    let (lo, hi) = range.unwrap();
    assert!(lo == -hi && (hi - 1.0).abs() < 0.1, "{lo} {hi}");
    assert!(c.iter().all(|p| p[0] > p[2]));
    let vc = render::vertex_colours(&m, render::ColourBy::Normals, None).unwrap();
    let (n, r) = (vc.colours, vc.range);
    assert!(r.is_none());
    // The vertex nearest +z is blue-ish (128, 128, 255).
    let top = (0..m.n_vertices())
        .max_by(|&a, &b| m.positions()[a].z.total_cmp(&m.positions()[b].z))
        .unwrap();
    assert!(n[top][2] >= 254 && (n[top][0] as i32 - 128).abs() < 3);
    assert!(render::vertex_colours(&m, render::ColourBy::Curvature, Some((2.0, 1.0))).is_err());
}

// ---- the `medsurf render` and `medsurf colorize` commands ----

use crate::util::{Dir, assert_exit, medsurf, repo_path, stderr};

fn png_of(path: &std::path::Path) -> (u32, u32, Vec<u8>) {
    decode_png(&std::fs::read(path).unwrap())
}

#[test]
fn cli_render_single_image_and_sheet() {
    let dir = Dir::new("render-cli");
    let fandisk = repo_path("tests/data/meshes/fandisk.off");
    let noisy = repo_path("tests/data/meshes/fandisk_noisy0.1.off");
    let mut imgs = Vec::new();
    for mode in ["flat", "curvature", "normals"] {
        let out = dir.join(&format!("{mode}.png"));
        let o = medsurf([
            "render".as_ref(),
            fandisk.as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
            "--mode".as_ref(),
            mode.as_ref(),
            "--width".as_ref(),
            "160".as_ref(),
            "--height".as_ref(),
            "120".as_ref(),
            "--supersample".as_ref(),
            "2".as_ref(),
        ]);
        assert_exit(&o, 0);
        let (w, h, data) = png_of(&out);
        assert_eq!((w, h), (160, 120));
        // The mesh is there: a good share of the pixels is not white.
        let ink = data.chunks(3).filter(|p| p != &[255, 255, 255]).count();
        assert!(ink > 160 * 120 / 5, "{mode}: {ink}");
        imgs.push(data);
    }
    assert_ne!(imgs[0], imgs[1]);
    assert_ne!(imgs[1], imgs[2]);
    assert_ne!(imgs[0], imgs[2]);
    // The two-mesh, three-mode sheet; the same command gives the same bytes.
    let sheet = dir.join("sheet.png");
    let args = |out: &std::path::Path| {
        let mut a: Vec<std::ffi::OsString> = vec![
            "render".into(),
            fandisk.clone().into(),
            noisy.clone().into(),
        ];
        for s in [
            "--mode",
            "flat,curvature,normals",
            "--width",
            "120",
            "--height",
            "90",
            "--view",
            "-40,25",
            "-o",
        ] {
            a.push(s.into());
        }
        a.push(out.into());
        a
    };
    assert_exit(&medsurf(args(&sheet)), 0);
    let (w, h, _) = png_of(&sheet);
    assert_eq!((w, h), (240, 270));
    let again = dir.join("again.png");
    assert_exit(&medsurf(args(&again)), 0);
    assert_eq!(
        std::fs::read(&sheet).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

#[test]
fn cli_render_errors_are_clear() {
    let dir = Dir::new("render-cli-errors");
    let fandisk = repo_path("tests/data/meshes/fandisk.off");
    let f = fandisk.to_str().unwrap();
    let out = dir.join("x.png");
    let o = out.to_str().unwrap();
    // Missing file.
    let r = medsurf(["render", "no/such/mesh.off", "-o", o]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains("no/such/mesh.off"), "{}", stderr(&r));
    // Malformed file.
    let bad = dir.join("bad.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 x 0\n").unwrap();
    let r = medsurf(["render", bad.to_str().unwrap(), "-o", o]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains("bad.off"), "{}", stderr(&r));
    // Impossible sizes.
    for (w, h) in [("0", "10"), ("20000", "10")] {
        let r = medsurf(["render", f, "-o", o, "--width", w, "--height", h]);
        assert_exit(&r, 1);
        assert!(stderr(&r).contains("impossible"), "{}", stderr(&r));
    }
    let r = medsurf([
        "render", f, "-o", o, "--width", "16000", "--height", "16000",
    ]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains("MiB"), "{}", stderr(&r));
    // Bad mode, bad view, wrong output extension, label count.
    assert_exit(&medsurf(["render", f, "-o", o, "--mode", "flat,shiny"]), 2);
    let r = medsurf(["render", f, "-o", o, "--view", "0,95"]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains("elevation"), "{}", stderr(&r));
    let r = medsurf(["render", f, "-o", dir.join("x.jpg").to_str().unwrap()]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains(".png"), "{}", stderr(&r));
    let r = medsurf(["render", f, f, "-o", o, "--label", "only-one"]);
    assert_exit(&r, 1);
    assert!(
        stderr(&r).contains("1 label(s) for 2 mesh(es)"),
        "{}",
        stderr(&r)
    );
    assert!(!out.exists());
    assert_eq!(dir.listing(), vec!["bad.off".to_string()]);
}

#[test]
fn cli_colorize_writes_vertex_colours() {
    let dir = Dir::new("colorize-cli");
    let fandisk = repo_path("tests/data/meshes/fandisk.off");
    let f = fandisk.to_str().unwrap();
    let out = dir.join("c.ply");
    let r = medsurf([
        "colorize",
        f,
        "-o",
        out.to_str().unwrap(),
        "--by",
        "curvature",
        "--ascii",
    ]);
    assert_exit(&r, 0);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("property uchar red") && text.contains("property uchar blue"));
    assert!(text.contains("comment curvature range"));
    // Same geometry as the input.
    let back = medsurf::mesh::io::read_mesh(&out).unwrap();
    let orig = medsurf::mesh::io::read_mesh(&fandisk).unwrap();
    assert_eq!(back.faces(), orig.faces());
    // Colours vary (red edges, blue grooves, near-white planes), with both ends of the map.
    let body = text.split("end_header").nth(1).unwrap();
    let colours: std::collections::BTreeSet<Vec<u8>> = body
        .lines()
        .filter(|l| !l.trim().is_empty())
        .take(orig.n_vertices())
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            t[t.len() - 3..]
                .iter()
                .map(|x| x.parse().unwrap())
                .collect()
        })
        .collect();
    assert!(colours.len() > 50, "{} colours", colours.len());
    assert!(colours.iter().any(|c| c[0] > c[2] + 100), "no red");
    assert!(colours.iter().any(|c| c[2] > c[0] + 100), "no blue");
    let n = dir.join("n.ply");
    let r = medsurf([
        "colorize",
        f,
        "-o",
        n.to_str().unwrap(),
        "--by",
        "normals",
        "--range",
        "-1,1",
    ]);
    assert_exit(&r, 0);
    let r = medsurf(["colorize", f, "-o", dir.join("c.obj").to_str().unwrap()]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains(".ply"), "{}", stderr(&r));
    let r = medsurf([
        "colorize",
        f,
        "-o",
        out.to_str().unwrap(),
        "--range",
        "1,-1",
    ]);
    assert_exit(&r, 1);
    assert!(stderr(&r).contains("range"), "{}", stderr(&r));
}
