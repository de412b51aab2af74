//! YAML pipelines: load -> segment -> marching cubes -> denoise passes -> PLY, with
//! volume-preservation checks and a machine-readable run report.

pub mod spec;
