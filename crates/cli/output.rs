//! Standard output that a closed pipe cannot crash: `curbfuse … | head` stops quietly with exit
//! code 0, as ripgrep does. Commands print through [`outln!`]/[`out!`] (which return the write
//! error to the caller instead of panicking like `println!`), and `main` maps a broken pipe
//! anywhere in an error's chain to a quiet exit 0 ([`is_broken_pipe`]).
use std::io::Write;

/// Write formatted text to stdout (no newline added); errors propagate with `?`.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::output::write_fmt(format_args!($($arg)*))
    };
}

/// Write a formatted line to stdout; errors propagate with `?`.
macro_rules! outln {
    () => {
        $crate::output::write_fmt(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::write_fmt(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// Write to stdout, flushing so that a closed reader is noticed at once.
pub(crate) fn write_fmt(args: std::fmt::Arguments<'_>) -> std::io::Result<()> {
    let mut lock = std::io::stdout().lock();
    lock.write_fmt(args)?;
    lock.flush()
}

/// Whether the error (or any cause in its chain) is a write into a closed pipe.
pub(crate) fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
