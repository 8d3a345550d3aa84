//! Training-step throughput of FusionNet on burn-flex (the same numbers as `curbfuse bench
//! train`): `cargo run --release -p curb-model --example bench_train -- [batch] [threads] [steps]`.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let batch = args.first().copied().unwrap_or(32);
    let threads = args.get(1).copied().unwrap_or(2);
    let steps = args.get(2).copied().unwrap_or(10);
    curb_model::train::set_threads(threads);
    for bn in [false, true] {
        let net = curb_model::FusionNetConfig::new().with_batchnorm(bn);
        let t = curb_model::bench::bench_train_step(&net, batch, 2, steps)?;
        println!(
            "burn-flex {}: batch {} threads {}: {:.1} images/s ({:.1} ms/step: fwd {:.1} bwd {:.1} opt {:.1}); infer {:.1} images/s",
            net.summary(),
            t.batch,
            t.threads,
            t.images_per_s,
            t.step_ms,
            t.forward_ms,
            t.backward_ms,
            t.optim_ms,
            t.infer_images_per_s
        );
    }
    Ok(())
}
