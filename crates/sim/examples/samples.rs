//! A contact sheet of simulated frames for eyeballing the renderer:
//! `cargo run --release -p curb-sim --example samples -- OUT.png [SEED]`; prints each tile's tags.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "samples.png".into());
    let seed: u64 = std::env::args().nth(2).map_or(Ok(1), |s| s.parse())?;
    let sim = curb_sim::Simulator::new(curb_sim::SimConfig::default())?;
    let (cols, rows, tile) = (6u32, 4u32, 225u32);
    let mut sheet = image::GrayImage::new(cols * tile, rows * tile);
    for k in 0..cols * rows {
        // Spread over walks so the sheet shows many scenes.
        let index = u64::from(k) * 37 + 5;
        let f = sim.frame(seed, index);
        let img = f.image.ok_or("no image")?.to_luma8();
        image::imageops::replace(
            &mut sheet,
            &img,
            i64::from((k % cols) * tile),
            i64::from((k / cols) * tile),
        );
        let d: Vec<String> = f
            .leddar
            .distances
            .iter()
            .map(|d| d.map_or("-".into(), |v| format!("{v:.2}")))
            .collect();
        println!(
            "tile {k}: {} {:?} step {:?} h {:.2} | {}",
            f.label,
            f.tags.values().collect::<Vec<_>>(),
            f.truth.step_distance_m.map(|v| (v * 100.0).round() / 100.0),
            f.truth.step_height_m,
            d.join(" ")
        );
    }
    sheet.save(&out)?;
    Ok(())
}
