//! curbfuse command-line library: one module per command; `main.rs` is a thin shell.
//!
//! Every command returns `anyhow::Result`; [`exit_code`] maps errors to the documented exit
//! codes (0 ok, 2 bad input, 1 internal error).

#[macro_use]
pub mod output;
pub mod commands;
pub mod eval;
pub mod progress;

pub use output::is_broken_pipe;

/// An error caused by the user's input (exit code 2). Wrap any error in it with
/// `.map_err(bad_input)` or return it directly.
#[derive(Debug)]
pub struct BadInput(pub anyhow::Error);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.0)
    }
}

impl std::error::Error for BadInput {}

/// Mark an error as bad input (exit code 2).
pub fn bad_input(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(BadInput(e.into()))
}

/// Exit code for an error: 2 when any cause is [`BadInput`], a curb-data error or a curb-report
/// bad-input error, else 1.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if cause.is::<BadInput>()
            || cause.is::<curb_data::Error>()
            || cause
                .downcast_ref::<curb_report::Error>()
                .is_some_and(curb_report::Error::is_bad_input)
        {
            return 2;
        }
    }
    1
}
