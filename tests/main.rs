//! End-to-end tests of the `curbfuse` binary, one module per area; each test gets its own temp
//! dir (see `util`).
// A failing unwrap or expect is a failing test, in helpers as in `#[test]` functions.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod util;

mod data_cli;
mod eval_cli;
mod gpu_cli;
mod igpr_cli;
mod import_cli;
mod infer_cli;
mod lidar_cli;
mod operating_cli;
mod sim_cli;
mod train_cli;
