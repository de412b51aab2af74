//! medsurf's integration tests, built as one binary (as ripgrep does). Each module tests one
//! stage or the CLI; `util` is the harness for running the `medsurf` binary.

mod util;

mod compare;
mod mesh_io;
