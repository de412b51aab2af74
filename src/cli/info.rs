//! `medsurf info FILE`: for a mesh, counts, bounding box, area, volume, mean edge length and
//! the validation report (closed, manifold, oriented, components, genus); for a volume
//! (NIfTI, MetaImage, NRRD, or a folder holding a DICOM series), the format, grid, spacing,
//! affine, where the affine came from, the voxel type and the intensity range, and for DICOM
//! the series read (UID, modality, description, slices, transfer syntax).

use anyhow::{Context, Result};
use medsurf::mesh::decimate::{InputDistance, distance_to_input};
use medsurf::mesh::intersect::{SelfIntersections, self_intersections};
use medsurf::mesh::io::read_mesh;
use medsurf::mesh::{
    Topology, ValidationReport, bounding_box, mean_edge_length, signed_volume, total_area,
};
use medsurf::volume::nifti::LoadParams;
use medsurf::volume::read::{detect_format, read_volume};
use medsurf::volume::threshold::intensity_range;
use nalgebra::Point3;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mesh file (.ply, .obj, .off, .stl), volume (.nii, .nii.gz, .mha, .mhd, .nrrd, .nhdr), or
    /// a folder of DICOM files (or one file in it).
    #[arg(value_name = "FILE")]
    pub mesh: PathBuf,
    /// DICOM: the SeriesInstanceUID to describe when the folder holds several series.
    #[arg(long, value_name = "UID")]
    pub series: Option<String>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also count self-intersections (exact predicates; faces that only touch do not count).
    #[arg(long)]
    pub self_intersections: bool,
    /// Also measure the symmetric Hausdorff and mean distances (mm) to another mesh, e.g. the
    /// input of `medsurf decimate`.
    #[arg(long, value_name = "MESH")]
    pub distance_to: Option<PathBuf>,
}

#[derive(Serialize)]
struct Info {
    file: String,
    vertices: usize,
    faces: usize,
    bbox_min: Option<[f64; 3]>,
    bbox_max: Option<[f64; 3]>,
    area: f64,
    volume: f64,
    mean_edge_length: f64,
    closed: bool,
    manifold: bool,
    oriented: bool,
    watertight: bool,
    genus: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    self_intersections: Option<SelfIntersections>,
    #[serde(skip_serializing_if = "Option::is_none")]
    distance_to: Option<DistanceTo>,
    validation: ValidationReport,
}

/// `--distance-to`: the other mesh and the distances to it.
#[derive(Serialize)]
struct DistanceTo {
    file: String,
    faces: usize,
    #[serde(flatten)]
    distance: InputDistance,
}

/// What `info` says of a volume.
#[derive(Serialize)]
struct VolumeInfo {
    file: String,
    format: &'static str,
    dims: [usize; 3],
    /// Frames of a 4D image (frame 0 is described).
    frames: usize,
    /// Voxel size along i, j, k in mm (column norms of the affine).
    spacing: [f64; 3],
    /// Voxel -> world (RAS mm) affine, row-major.
    affine: [[f64; 4]; 4],
    affine_source: String,
    /// NIfTI: the header's sform and qform (RAS mm) when their codes are set, used or not, and
    /// the largest distance between where they place a voxel.
    sform: Option<[[f64; 4]; 4]>,
    qform: Option<[[f64; 4]; 4]>,
    sform_qform_difference_mm: Option<f64>,
    datatype: String,
    intensity_min: Option<f32>,
    intensity_max: Option<f32>,
    nonfinite_voxels: usize,
    /// World (RAS mm) bounding box of the voxel centres.
    world_min: [f64; 3],
    world_max: [f64; 3],
    /// For a DICOM series: the series read, its slices and transfer syntax.
    #[serde(skip_serializing_if = "Option::is_none")]
    dicom: Option<medsurf::volume::DicomSeriesInfo>,
    warnings: Vec<String>,
}

/// True when `path` is to be described as a volume: a folder (a DICOM series), or not a mesh
/// extension and a volume format by content or name.
fn is_volume(path: &std::path::Path) -> bool {
    if path.is_dir() {
        return true;
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if ["ply", "obj", "off", "stl"].contains(&ext.as_str()) {
        return false;
    }
    matches!(detect_format(path), Ok(Some(_)))
}

fn volume_info(args: &Args) -> Result<()> {
    let params = LoadParams {
        series: args.series.clone(),
        ..LoadParams::default()
    };
    let l = read_volume(&args.mesh, &params)?;
    let v = &l.volume;
    let m = v.voxel_to_world();
    let affine: [[f64; 4]; 4] = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
    let spacing = [0, 1, 2].map(|c| m.fixed_view::<3, 1>(0, c).norm());
    let [nx, ny, nz] = v.dims();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for i in [0, nx - 1] {
        for j in [0, ny - 1] {
            for k in [0, nz - 1] {
                let p = v.voxel_to_world_point(Point3::new(i as f64, j as f64, k as f64));
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
    }
    let range = intensity_range(v);
    let info = VolumeInfo {
        file: args.mesh.display().to_string(),
        format: l.format.as_str(),
        dims: v.dims(),
        frames: l.header.frames,
        spacing,
        affine,
        affine_source: l.affine_fields.clone(),
        sform: l.header.sform,
        qform: l.header.qform,
        sform_qform_difference_mm: l.header.sform_qform_difference_mm,
        datatype: l.header.datatype_name.clone(),
        intensity_min: range.map(|r| r.0),
        intensity_max: range.map(|r| r.1),
        nonfinite_voxels: l.nonfinite_voxels,
        world_min: lo,
        world_max: hi,
        dicom: l.dicom.clone(),
        warnings: l.warnings.clone(),
    };
    if args.json {
        println!("{}", serde_json::to_string(&info)?);
        return Ok(());
    }
    println!("file              {}", info.file);
    println!("format            {}", info.format);
    if let Some(d) = &info.dicom {
        println!("series UID        {}", d.series_uid);
        println!(
            "series            {} {:?}, {} slice(s), {:.6} mm apart",
            if d.modality.is_empty() {
                "?"
            } else {
                &d.modality
            },
            d.description,
            d.slices,
            d.slice_spacing
        );
        println!("transfer syntax   {}", d.transfer_syntax);
        if !d.other_series.is_empty() {
            println!(
                "other series      {} (choose with --series UID): {}",
                d.other_series.len(),
                d.other_series.join(", ")
            );
        }
    }
    println!("dims              {} x {} x {}", nx, ny, nz);
    if info.frames > 1 {
        println!("frames            {} (frame 0 shown)", info.frames);
    }
    println!(
        "spacing (mm)      {:.6} {:.6} {:.6}",
        spacing[0], spacing[1], spacing[2]
    );
    println!("datatype          {}", info.datatype);
    println!("affine source     {}", info.affine_source);
    for (r, row) in affine.iter().take(3).enumerate() {
        let label = if r == 0 { "affine (RAS mm)" } else { "" };
        println!(
            "{label:<18}{:>12.6} {:>12.6} {:>12.6} {:>12.6}",
            row[0], row[1], row[2], row[3]
        );
    }
    if let Some(d) = info.sform_qform_difference_mm {
        println!("sform vs qform    up to {d:.6} mm apart");
    }
    println!("world min (RAS)   {:.6} {:.6} {:.6}", lo[0], lo[1], lo[2]);
    println!("world max (RAS)   {:.6} {:.6} {:.6}", hi[0], hi[1], hi[2]);
    match range {
        Some((a, b)) => println!("intensity range   {a} .. {b}"),
        None => println!("intensity range   - (no finite voxel)"),
    }
    if info.nonfinite_voxels > 0 {
        println!("non-finite voxels {}", info.nonfinite_voxels);
    }
    for w in &info.warnings {
        println!("warning           {w}");
    }
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    if is_volume(&args.mesh) {
        if args.distance_to.is_some() {
            anyhow::bail!(
                "--distance-to compares two meshes, but {} is a volume",
                args.mesh.display()
            );
        }
        return volume_info(&args);
    }
    if args.series.is_some() {
        anyhow::bail!(
            "--series applies to DICOM series, but {} is not a volume",
            args.mesh.display()
        );
    }
    let mesh = read_mesh(&args.mesh).context("cannot read the mesh")?;
    let distance_to = match &args.distance_to {
        Some(p) => {
            let other = read_mesh(p)
                .with_context(|| format!("cannot read the mesh {} (--distance-to)", p.display()))?;
            let distance = distance_to_input(&mesh, &other)
                .with_context(|| format!("cannot measure the distance to {}", p.display()))?;
            Some(DistanceTo {
                file: p.display().to_string(),
                faces: other.n_faces(),
                distance,
            })
        }
        None => None,
    };
    let report = Topology::build(&mesh).validate(&mesh);
    let bbox = bounding_box(&mesh);
    let info = Info {
        file: args.mesh.display().to_string(),
        vertices: mesh.n_vertices(),
        faces: mesh.n_faces(),
        bbox_min: bbox.map(|b| [b.0.x, b.0.y, b.0.z]),
        bbox_max: bbox.map(|b| [b.1.x, b.1.y, b.1.z]),
        area: total_area(&mesh),
        volume: signed_volume(&mesh),
        mean_edge_length: mean_edge_length(&mesh),
        closed: report.is_closed(),
        manifold: report.is_manifold(),
        oriented: report.is_oriented(),
        watertight: report.is_watertight(),
        genus: report.genus(),
        self_intersections: args.self_intersections.then(|| self_intersections(&mesh)),
        distance_to,
        validation: report,
    };
    if args.json {
        println!("{}", serde_json::to_string(&info)?);
        return Ok(());
    }
    let r = &info.validation;
    let yes = |b: bool| if b { "yes" } else { "no" };
    println!("file              {}", info.file);
    println!("vertices          {}", info.vertices);
    println!("faces             {}", info.faces);
    println!("edges             {}", r.edges);
    if let (Some(lo), Some(hi)) = (info.bbox_min, info.bbox_max) {
        println!("bbox min          {:.6} {:.6} {:.6}", lo[0], lo[1], lo[2]);
        println!("bbox max          {:.6} {:.6} {:.6}", hi[0], hi[1], hi[2]);
    }
    println!("area              {:.6}", info.area);
    println!("volume (signed)   {:.6}", info.volume);
    println!("mean edge length  {:.6}", info.mean_edge_length);
    println!("components        {}", r.components);
    println!(
        "closed            {} ({} boundary edges)",
        yes(info.closed),
        r.boundary_edges
    );
    println!(
        "manifold          {} ({} non-manifold edges, {} non-manifold vertices)",
        yes(info.manifold),
        r.non_manifold_edges,
        r.non_manifold_vertices
    );
    println!(
        "oriented          {} ({} inconsistent edges)",
        yes(info.oriented),
        r.inconsistent_edges
    );
    println!("watertight        {}", yes(info.watertight));
    println!("euler char.       {}", r.euler_characteristic);
    match info.genus {
        Some(g) => println!("genus             {g}"),
        None => println!("genus             - (not a closed manifold)"),
    }
    if let Some(si) = &info.self_intersections {
        println!(
            "self-intersect.   {} faces in {} crossing pairs",
            si.faces, si.pairs
        );
    }
    println!("zero-area faces   {}", r.zero_area_faces);
    println!("unreferenced v.   {}", r.unreferenced_vertices);
    if let Some(d) = &info.distance_to {
        println!("distance to       {} ({} faces)", d.file, d.faces);
        println!(
            "  Hausdorff       {:.6} mm (this -> it {:.6}, it -> this {:.6})",
            d.distance.hausdorff, d.distance.result_to_input_max, d.distance.input_to_result_max
        );
        println!(
            "  mean            {:.6} mm (this -> it {:.6}, it -> this {:.6})",
            d.distance.mean, d.distance.result_to_input_mean, d.distance.input_to_result_mean
        );
    }
    Ok(())
}
