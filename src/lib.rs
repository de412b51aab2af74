//! # medsurf
//!
//! Medical image volumes (MRI, CT, 3D ultrasound) to clean, watertight, detail-preserving
//! surface meshes.
//!
//! The library follows the data flow of its pipeline:
//!
//! | stage | module | what |
//! |---|---|---|
//! | load | [`volume`] | NIfTI-1/2 into a [`volume::Volume`] with its voxel -> world (RAS mm) affine |
//! | segment | [`volume`] | threshold, largest component, hole filling -> a [`volume::Mask`] |
//! | surface | [`surface`] | marching cubes -> a closed, manifold, outward [`mesh::TriMesh`] in world mm |
//! | denoise | [`denoise`] | Hurtado's adaptive patches (staircase pass, noise pass) |
//! | measure | [`metrics`] | the nine evaluation metrics of Hurtado (2018), chapter 6 |
//! | run | [`pipeline`] | YAML pipelines, volume-preservation checks, run reports |
//!
//! ## Conventions
//! - Meshes: `f64` positions, `[u32; 3]` faces, counter-clockwise seen from outside, so the
//!   signed volume of a closed surface is positive.
//! - World coordinates are millimetres in RAS (x from left to Right, y from
//!   posterior to Anterior, z from inferior to Superior), as NIfTI defines them; LPS output negates x
//!   and y.
//! - Every parallel computation gives bit-identical results for any number of threads.

pub mod compare;
pub mod denoise;
pub mod io_util;
pub mod mesh;
pub mod metrics;
pub mod pipeline;
pub mod progress;
pub mod render;
pub mod surface;
pub mod volume;

pub use mesh::{Topology, TriMesh};
