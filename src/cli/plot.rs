//! `kinevo plot`: the thesis' fitness figures (Figs. 4.12–4.22) from a run's history — best,
//! mean and worst fitness per generation with a vertical line where the trial count rose, and
//! the mean of each fitness component per generation below.

use std::path::PathBuf;
use std::process::ExitCode;

use kinevo_master::history::{GenerationRecord, read_history_file};
use plotters::prelude::*;

use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The run directory.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Output file (SVG; default RUN_DIR/fitness.svg).
    #[arg(long, short = 'o')]
    pub out: Option<PathBuf>,
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

pub fn run(args: PlotArgs) -> anyhow::Result<ExitCode> {
    let history = read_history_file(&args.run_dir.join("history.jsonl")).map_err(anyhow::Error::msg)?;
    anyhow::ensure!(!history.is_empty(), "{} has no finished generation yet", args.run_dir.display());
    let out = args.out.unwrap_or_else(|| args.run_dir.join("fitness.svg"));
    anyhow::ensure!(
        out.extension().is_some_and(|e| e.eq_ignore_ascii_case("svg")),
        "{}: kinevo plot writes SVG; name the file *.svg",
        out.display()
    );
    draw(&history, &out).map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.display()))?;
    say!("{}: {} generations", out.display(), history.len());
    Ok(ExitCode::SUCCESS)
}

fn draw(history: &[GenerationRecord], out: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let n = history.len() as u32;
    let x_max = n.max(2) - 1;
    let root = SVGBackend::new(out, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(420);

    let lo = history.iter().map(|r| r.worst_fitness).fold(0.0f64, f64::min);
    let hi = history.iter().map(|r| r.best_fitness).fold(0.0f64, f64::max).max(1e-3) * 1.05;
    let mut chart = ChartBuilder::on(&top)
        .caption("fitness", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0u32..x_max, lo..hi)?;
    chart.configure_mesh().x_desc("generation").y_desc("fitness").draw()?;
    // Where the trial count rose: every later generation uses more placements.
    for w in history.windows(2) {
        if w[1].trials_per_individual > w[0].trials_per_individual {
            let g = w[1].generation;
            chart.draw_series(LineSeries::new([(g, lo), (g, hi)], BLACK.mix(0.3)))?;
        }
    }
    type Series = (&'static str, fn(&GenerationRecord) -> f64, RGBColor);
    let series: [Series; 3] = [
        ("best", |r| r.best_fitness, COLOURS[2]),
        ("mean", |r| r.mean_fitness, COLOURS[0]),
        ("worst", |r| r.worst_fitness, COLOURS[3]),
    ];
    for (name, value, colour) in series {
        chart
            .draw_series(LineSeries::new(history.iter().map(|r| (r.generation, value(r))), colour))?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;

    let names = &history[0].component_names;
    let c_hi = history.iter().flat_map(|r| r.component_means.iter().copied()).fold(0.0f64, f64::max).max(1e-3) * 1.05;
    let mut chart = ChartBuilder::on(&bottom)
        .caption("mean of each component", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0u32..x_max, 0.0..c_hi)?;
    chart.configure_mesh().x_desc("generation").draw()?;
    for (k, name) in names.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(history.iter().map(|r| (r.generation, r.component_means[k])), colour))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
