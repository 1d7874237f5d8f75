//! `scanservo placement-study`: the search of `scanservo::sim::placement_search`, its
//! table, the closed loop of the best poses and A.1's as a sweep, and `placement.png`.

use std::sync::atomic::AtomicBool;

use anyhow::Context;

use crate::sweep;

/// `scanservo placement-study`: the search, its table, the closed-loop sweep and the plot.
pub fn run(
    config: &scanservo::sim::PlacementConfig,
    scenarios: usize,
    out: &std::path::Path,
    jobs: usize,
    interrupted: &AtomicBool,
) -> anyhow::Result<()> {
    eprintln!(
        "placement study (thesis §6): rating {} scanner poses along the course ...",
        config.candidates
    );
    let search = scanservo::sim::placement_search(config)?;
    print_search(&search);
    let path = crate::console::write_json(out, "placement.json", &search)?;
    eprintln!("written {}", path.display());
    let spec = out.join("closed_loop.toml");
    std::fs::write(&spec, search.closed_loop_spec(scenarios, config.seed))
        .with_context(|| format!("writing {}", spec.display()))?;
    let options = sweep::Options {
        spec,
        out: out.join("closed_loop"),
        jobs,
        quiet: false,
    };
    let rows = sweep::run(&options, interrupted)?;
    let chosen: Vec<&scanservo::sim::Candidate> = std::iter::once(&search.appendix)
        .chain(
            search
                .candidates
                .iter()
                .filter(|c| c.infeasible.is_none())
                .take(config.closed_loop),
        )
        .collect();
    let worst = |name: &str, key: &str| {
        rows.values()
            .filter(|r| {
                r.columns
                    .iter()
                    .any(|(k, v)| k == "case" && v.as_str() == Some(name))
            })
            .map(|r| sweep::float(r, key).unwrap_or(f64::INFINITY))
            .fold(0.0, f64::max)
    };
    let poses: Vec<scanservo::sim::PlacedPose> = chosen
        .iter()
        .map(|c| scanservo::sim::PlacedPose {
            name: &c.name,
            observability: &c.observability,
            max_total_error_mm: worst(&c.name, "max_total_error_mm"),
            max_total_error_deg: worst(&c.name, "max_total_error_deg"),
        })
        .collect();
    let plot = out.join("placement.png");
    scanservo::sim::write_placement_plot(&search.course_m, &poses, &plot)?;
    print_results(&chosen, &worst);
    eprintln!("written {}", plot.display());
    Ok(())
}

/// The search's table: how many poses are feasible, A.1's and the ten best.
fn print_search(search: &scanservo::sim::PlacementSearch) {
    let feasible = search
        .candidates
        .iter()
        .filter(|c| c.infeasible.is_none())
        .count();
    println!(
        "{feasible} of {} poses feasible (the housing clear of tool and workpiece)",
        search.candidates.len()
    );
    println!(
        "{:<10} {:>12} {:>9} {:>9} {:>10}",
        "pose", "worst obs.", "tilt deg", "dist mm", "min points"
    );
    for c in std::iter::once(&search.appendix).chain(search.candidates.iter().take(10)) {
        let distance = match c.distance_m {
            d if d.is_finite() => format!("{:.0}", d * 1e3),
            _ => "-".into(),
        };
        println!(
            "{:<10} {:>12.3e} {:>9.1} {:>9} {:>10}",
            c.name,
            c.worst_observability,
            c.tilt_deg,
            distance,
            c.points.iter().min().copied().unwrap_or(0)
        );
    }
}

/// The closed loop's table of the `chosen` poses (`worst(pose, key)` their worst value of a
/// summary key over the runs), and the best of them.
fn print_results(chosen: &[&scanservo::sim::Candidate], worst: &dyn Fn(&str, &str) -> f64) {
    println!(
        "{:<10} {:>12} {:>16} {:>16}",
        "pose", "worst obs.", "worst max mm", "worst max deg"
    );
    for c in chosen {
        println!(
            "{:<10} {:>12.3e} {:>16.4} {:>16.4}",
            c.name,
            c.worst_observability,
            worst(&c.name, "max_total_error_mm"),
            worst(&c.name, "max_total_error_deg")
        );
    }
    // The best: the smallest worst-case error, translation and rotation weighed alike (mm
    // against deg, both about 0.01 here).
    let score = |c: &&scanservo::sim::Candidate| {
        worst(&c.name, "max_total_error_mm").max(worst(&c.name, "max_total_error_deg"))
    };
    if let Some(best) = chosen.iter().min_by(|a, b| score(a).total_cmp(&score(b))) {
        println!(
            "best: {} (worst max total error {:.4} mm / {:.4} deg; A.1: {:.4} mm / {:.4} deg)",
            best.name,
            worst(&best.name, "max_total_error_mm"),
            worst(&best.name, "max_total_error_deg"),
            worst("A.1", "max_total_error_mm"),
            worst("A.1", "max_total_error_deg")
        );
    }
}
