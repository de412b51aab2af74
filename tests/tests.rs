//! medsurf's integration tests, built as one binary (as ripgrep does). Each module tests one
//! stage or the CLI; `util` is the harness for running the `medsurf` binary.

mod decimate;
mod denoise;
mod folds;
mod fuzz_corpus;
mod labels;
mod render;
mod surface;
mod util;

mod batch;
mod cli_foundation;
mod compare;
mod mesh_io;
mod mesh_phantom;
mod metrics;
mod pipeline;
mod volume;
mod volume_dicom;
mod volume_formats;
