//! Loader benchmark without the CLI: `cargo run --release -p curb-data --example bench_loader --
//! WORK_DIR [FRAMES=40000] [THREADS=2]`.
fn main() -> curb_data::Result<()> {
    let mut args = std::env::args().skip(1);
    let work =
        std::path::PathBuf::from(args.next().unwrap_or_else(|| "target/bench-loader".into()));
    let frames = args.next().and_then(|s| s.parse().ok()).unwrap_or(40_000);
    let threads = args.next().and_then(|s| s.parse().ok()).unwrap_or(2);
    for line in curb_data::bench::synthetic_loader_bench(&work, frames, threads)? {
        println!("{line}");
    }
    Ok(())
}
