//! What writing `run.mcap` costs the closed loop, in wall-clock time: the default run (scene
//! built once) without and with the Foxglove recording, alternating, so that the machine's
//! drift over minutes hits both alike (criterion's groups run one after the other).
//!
//! ```sh
//! cargo run --release --example mcap_cost -- 10 [preset]
//! ```

use std::time::Instant;

use scanservo::sim::{FoxgloveRecorder, Scenario, Scene, simulate, simulate_with};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let pairs: usize = args.next().map_or(Ok(10), |a| a.parse())?;
    let preset = args.next().unwrap_or_else(|| "estimation".into());
    let scene = Scene::new(&Scenario::preset(&preset)?)?;
    let dir = std::env::temp_dir().join(format!("scanservo-mcap-cost-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("run.mcap");
    let (mut without, mut with, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for pair in 0..pairs.max(1) {
        let started = Instant::now();
        let r = simulate(&scene, |_| true);
        let t_without = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let mut recorder = FoxgloveRecorder::mcap(&path)?;
        let r_mcap = simulate_with(&scene, Some(&mut recorder), |_| true);
        let t_with = started.elapsed().as_secs_f64();
        if let Some(e) = r.error.or(r_mcap.error) {
            return Err(e.into());
        }
        eprintln!("pair {pair}: {t_without:.3} s without, {t_with:.3} s with");
        without.push(t_without);
        with.push(t_with);
        ratios.push(t_with / t_without);
    }
    let size = std::fs::metadata(&path)?.len();
    std::fs::remove_dir_all(&dir)?;
    println!(
        "preset {preset}, {} pairs: median {:.3} s without, {:.3} s with MCAP; median ratio \
         {:.3} (+{:.1} %); run.mcap {:.2} MB",
        with.len(),
        median(without),
        median(with),
        median(ratios.clone()),
        100.0 * (median(ratios) - 1.0),
        size as f64 / 1e6
    );
    Ok(())
}
