//! `medsurf info MESH`: counts, bounding box, area, volume, mean edge length and the
//! validation report (closed, manifold, oriented, components, genus).

use anyhow::{Context, Result};
use medsurf::mesh::intersect::{SelfIntersections, self_intersections};
use medsurf::mesh::io::read_mesh;
use medsurf::mesh::{
    Topology, ValidationReport, bounding_box, mean_edge_length, signed_volume, total_area,
};
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mesh file (.ply, .obj, .off, .stl).
    pub mesh: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also count self-intersections (exact predicates; faces that only touch do not count).
    #[arg(long)]
    pub self_intersections: bool,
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
    validation: ValidationReport,
}

pub fn run(args: Args) -> Result<()> {
    let mesh = read_mesh(&args.mesh).context("cannot read the mesh")?;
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
    Ok(())
}
