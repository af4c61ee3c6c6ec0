//! Plots the window benchmark: time per `update` against the window size `n_pc` (10 to
//! 1000, 4 points) for every windowed estimator, with kalman (no window) as a reference,
//! from criterion's medians (`target/criterion/window_<estimator>/npc/<n_pc>/new/estimates.json`)
//! into `figures/scaling.svg`, and prints the growth orders; also prints the table of the
//! scaling benchmark (`scaling_<estimator>/npc<n_pc>/<N>`: time against the number of
//! points `N`) when its results are there.
//!
//! ```text
//! cargo bench -p vsloss-estimators --bench window     # the figure's data
//! cargo bench -p vsloss-estimators --bench scaling    # the N table (optional)
//! cargo run --release -p vsloss-experiments --bin scaling -- [--criterion DIR] [--out FILE]
//! ```

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use vsloss_experiments::figures::{render_line_chart, LineChart, Marker, Series, SeriesStyle};
use vsloss_experiments::output::write_atomic;

const POINTS: [usize; 4] = [4, 16, 64, 256];
const WINDOWS: [usize; 3] = [10, 50, 200];
const ESTIMATORS: [&str; 5] = ["paper-eq24", "exact-ls", "argmin-ls", "focal-refinement", "kalman"];
/// The window benchmark's estimators and window sizes.
const WINDOWED: [&str; 5] = ["paper-eq24", "exact-ls", "algebraic-ls", "argmin-ls", "focal-refinement"];
const WINDOW_SIZES: [usize; 5] = [10, 30, 100, 300, 1000];
const MARKERS: [Marker; 3] = [Marker::Circle, Marker::Square, Marker::Triangle];

/// Criterion's median of benchmark `group/function/param`, ns (`None` if it was not run).
fn median_ns(dir: &Path, group: &str, function: &str, param: usize) -> Result<Option<f64>> {
    let path = dir.join(group).join(function).join(param.to_string()).join("new/estimates.json");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(None) };
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))?;
    let m = v["median"]["point_estimate"].as_f64().with_context(|| format!("{}: no median", path.display()))?;
    Ok(Some(m))
}

/// Least-squares slope of `log t` against `log x`.
fn slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let (lx, ly): (Vec<f64>, Vec<f64>) = points.iter().map(|(x, y)| (x.ln(), y.ln())).unzip();
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let sxy: f64 = lx.iter().zip(&ly).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = lx.iter().map(|x| (x - mx) * (x - mx)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

fn fmt_slope(s: Option<f64>) -> String {
    s.map_or_else(|| "-".to_string(), |s| format!("{s:.2}"))
}

/// The scaling benchmark's table (time against `N` per window), if it was run.
fn print_points_table(dir: &Path) -> Result<()> {
    let mut table: Vec<(String, usize, Vec<Option<f64>>)> = Vec::new();
    let mut header = false;
    for name in ESTIMATORS {
        let windows: Vec<Option<usize>> =
            if name == "kalman" { vec![None] } else { WINDOWS.iter().map(|w| Some(*w)).collect() };
        for n_pc in windows {
            let function = n_pc.map_or_else(|| "nowindow".to_string(), |n| format!("npc{n}"));
            let group = format!("scaling_{name}");
            let times: Vec<Option<f64>> =
                POINTS.iter().map(|&n| median_ns(dir, &group, &function, n)).collect::<Result<_>>()?;
            let fit: Vec<(f64, f64)> =
                POINTS.iter().zip(&times).filter_map(|(n, t)| t.map(|t| (*n as f64, t))).collect();
            if fit.is_empty() {
                continue;
            }
            if !header {
                println!("\n| estimator | n_pc | N = 4 | N = 16 | N = 64 | N = 256 | slope in N |");
                println!("|---|---|---|---|---|---|---|");
                header = true;
            }
            let cells: Vec<String> =
                times.iter().map(|t| t.map_or_else(|| "-".to_string(), |t| format!("{:.2} us", t / 1e3))).collect();
            let label = n_pc.map_or_else(|| "-".to_string(), |n| n.to_string());
            println!("| {name} | {label} | {} | {} |", cells.join(" | "), fmt_slope(slope(&fit)));
            table.push((name.to_string(), n_pc.unwrap_or(0), times));
        }
    }
    if !header {
        return Ok(());
    }
    println!();
    println!("| estimator | N | slope in n_pc (10 to 200) |");
    println!("|---|---|---|");
    for name in ESTIMATORS.iter().filter(|n| **n != "kalman") {
        for (p, n) in POINTS.iter().enumerate() {
            let fit: Vec<(f64, f64)> = table
                .iter()
                .filter(|(e, _, _)| e == name)
                .filter_map(|(_, w, times)| times[p].map(|t| (*w as f64, t)))
                .collect();
            println!("| {name} | {n} | {} |", fmt_slope(slope(&fit)));
        }
    }
    Ok(())
}

fn main() -> Result<()> {
    let mut dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/criterion");
    if let Ok(t) = std::env::var("CARGO_TARGET_DIR") {
        dir = PathBuf::from(t).join("criterion");
    }
    let mut out = Path::new(env!("CARGO_MANIFEST_DIR")).join("../figures/scaling.svg");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--criterion" => dir = PathBuf::from(args.next().context("--criterion needs a directory")?),
            "--out" => out = PathBuf::from(args.next().context("--out needs a file")?),
            other => bail!("unknown argument `{other}` (use --criterion DIR, --out FILE)"),
        }
    }

    let mut chart = LineChart::new(
        "Time per update against the window n_pc, 4 points (criterion medians)",
        "window n_pc [frames]",
        "time per update [µs]",
    );
    chart.x_log = true;
    chart.y_log = true;
    println!("| estimator | {} | slope in n_pc |", WINDOW_SIZES.map(|n| format!("n_pc = {n}")).join(" | "));
    println!("|---|{}---|", "---|".repeat(WINDOW_SIZES.len()));
    for (e, name) in WINDOWED.iter().enumerate() {
        let group = format!("window_{name}");
        let times: Vec<Option<f64>> =
            WINDOW_SIZES.iter().map(|&n| median_ns(&dir, &group, "npc", n)).collect::<Result<_>>()?;
        let fit: Vec<(f64, f64)> =
            WINDOW_SIZES.iter().zip(&times).filter_map(|(n, t)| t.map(|t| (*n as f64, t))).collect();
        if fit.is_empty() {
            continue;
        }
        let cells: Vec<String> =
            times.iter().map(|t| t.map_or_else(|| "-".to_string(), |t| format!("{:.2} µs", t / 1e3))).collect();
        println!("| {name} | {} | {} |", cells.join(" | "), fmt_slope(slope(&fit)));
        let style = SeriesStyle::palette(e).with_marker(MARKERS[e % 3], 1);
        let style = if e >= 3 { style.dashed() } else { style };
        let pts = fit.iter().map(|(n, t)| (*n, Some(t / 1e3))).collect();
        chart.series.push(Series::new(*name, pts, style));
    }
    if let Some(t) = median_ns(&dir, "window_kalman", "nowindow", 4)? {
        println!("| kalman (no window) | {:.2} µs | | | | | - |", t / 1e3);
        let ends = [WINDOW_SIZES[0], WINDOW_SIZES[WINDOW_SIZES.len() - 1]];
        let pts = ends.iter().map(|&n| (n as f64, Some(t / 1e3))).collect();
        chart.series.push(Series::new("kalman (no window)", pts, SeriesStyle::palette(WINDOWED.len()).dotted()));
    }
    if chart.series.is_empty() {
        bail!("no window results under {}; run `cargo bench -p vsloss-estimators --bench window` first", dir.display());
    }
    print_points_table(&dir)?;
    let svg = render_line_chart(&chart).context("rendering the scaling chart")?;
    write_atomic(&out, svg.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    println!("\nwrote {}", out.display());
    Ok(())
}
