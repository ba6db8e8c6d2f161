//! The figures kinevo draws, for every command that writes one: the thesis' fitness figure
//! (Figs. 4.12–4.22: best, mean and worst fitness per generation with a vertical line where the
//! trial count rose, and the mean of each fitness component per generation below), a trial's
//! palm path in 3-D (Figs. 4.5 and 4.7), the report's sweep bands (their data from
//! [`kinevo_analysis`]), and the fonts and colours they share.

use std::path::Path;

use kinevo_analysis::Spread;
use kinevo_analysis::replay::TrialPaths;
use kinevo_analysis::sweep::{SeedRun, Sweep};
use kinevo_master::history::GenerationRecord;
use plotters::coord::Shift;
use plotters::prelude::*;

pub const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The fitness figure of `history`, as SVG or PNG by `out`'s extension.
pub fn draw_history(history: &[GenerationRecord], out: &Path) -> anyhow::Result<()> {
    let drawn = match ImageFormat::of(out)? {
        ImageFormat::Svg => {
            draw_history_on(SVGBackend::new(out, SIZE).into_drawing_area(), history)
        }
        ImageFormat::Png => {
            draw_history_on(BitMapBackend::new(out, SIZE).into_drawing_area(), history)
        }
    };
    drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.display()))
}

const SIZE: (u32, u32) = (900, 800);
/// The largest magnitude a fitness axis shows: plotters' key points overflow on wider ranges.
const AXIS_LIMIT: f64 = 1e9;

/// The image formats kinevo draws, chosen by the output file's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Svg,
    Png,
}

impl ImageFormat {
    pub fn of(path: &Path) -> anyhow::Result<ImageFormat> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("svg") => Ok(ImageFormat::Svg),
            Some("png") => Ok(ImageFormat::Png),
            _ => anyhow::bail!(
                "{}: kinevo draws SVG or PNG; name the file *.svg or *.png",
                path.display()
            ),
        }
    }
}

/// Text is laid out with a font built into the binary (an ASCII subset of DejaVu Sans), so
/// plots look the same everywhere and a fresh machine needs no system font library.
pub fn register_fonts() {
    static FONT: std::sync::Once = std::sync::Once::new();
    FONT.call_once(|| {
        let bytes = include_bytes!("../assets/fonts/DejaVuSans-subset.ttf");
        // The font is part of the binary and parsed in a test: it cannot be invalid.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

fn draw_history_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    history: &[GenerationRecord],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    register_fonts();
    let n = history.len() as u32;
    let x_max = n.max(2) - 1;
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(420);

    // Only finite values up to AXIS_LIMIT set a range or are drawn: an infinite range would
    // never finish laying out its key points, a huge one overflows them.
    let finite = |v: &f64| v.is_finite() && v.abs() <= AXIS_LIMIT;
    let lo = history
        .iter()
        .map(|r| r.worst_fitness)
        .filter(finite)
        .fold(0.0f64, f64::min)
        .max(-AXIS_LIMIT);
    let hi = (history
        .iter()
        .map(|r| r.best_fitness)
        .filter(finite)
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.05)
        .min(AXIS_LIMIT);
    let mut chart = ChartBuilder::on(&top)
        .caption("fitness", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0u32..x_max, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc("generation")
        .y_desc("fitness")
        .draw()?;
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
            .draw_series(LineSeries::new(
                history
                    .iter()
                    .map(|r| (r.generation, value(r)))
                    .filter(|p| finite(&p.1)),
                colour,
            ))?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;

    let names = &history[0].component_names;
    let c_hi = (history
        .iter()
        .flat_map(|r| r.component_means.iter().copied())
        .filter(finite)
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.05)
        .min(AXIS_LIMIT);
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
            .draw_series(LineSeries::new(
                history
                    .iter()
                    .map(|r| (r.generation, r.component_means[k]))
                    .filter(|p| finite(&p.1)),
                colour,
            ))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The 3-D plot of a trial (the thesis' Figs. 4.5 and 4.7): the palm's path from its start
/// (circle) to its end (cross), and the ball's. The root frame's z is up, so it is drawn as
/// the vertical axis.
pub fn draw_paths(paths: &TrialPaths, title: &str, out: &Path) -> anyhow::Result<()> {
    let drawn = match ImageFormat::of(out)? {
        ImageFormat::Svg => draw_paths_on(
            SVGBackend::new(out, (800, 700)).into_drawing_area(),
            paths,
            title,
        ),
        ImageFormat::Png => draw_paths_on(
            BitMapBackend::new(out, (800, 700)).into_drawing_area(),
            paths,
            title,
        ),
    };
    drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.display()))
}

fn draw_paths_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    paths: &TrialPaths,
    title: &str,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    register_fonts();
    root.fill(&WHITE)?;
    let all = || paths.palm.iter().chain(&paths.ball);
    let range = |axis: usize| {
        let lo = all().map(|p| p[axis]).fold(f64::INFINITY, f64::min);
        let hi = all().map(|p| p[axis]).fold(f64::NEG_INFINITY, f64::max);
        let pad = ((hi - lo) * 0.1).max(0.01);
        (lo - pad)..(hi + pad)
    };
    // Plot axes (x, y, z) = root frame (x, z, y): plotters' second axis is the vertical one.
    let point = |p: &[f64; 3]| (p[0], p[2], p[1]);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(20)
        .build_cartesian_3d(range(0), range(2), range(1))?;
    chart.with_projection(|mut p| {
        p.yaw = 0.6;
        p.pitch = 0.35;
        p.scale = 0.85;
        p.into_matrix()
    });
    chart
        .configure_axes()
        .x_labels(5)
        .y_labels(5)
        .z_labels(5)
        .draw()?;
    let (palm_colour, ball_colour) = (COLOURS[0], COLOURS[3]);
    chart
        .draw_series(LineSeries::new(
            paths.palm.iter().map(point),
            palm_colour.stroke_width(2),
        ))?
        .label("palm (x, y, z up)")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], palm_colour));
    chart
        .draw_series(LineSeries::new(paths.ball.iter().map(point), ball_colour))?
        .label("ball")
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], ball_colour));
    if let (Some(start), Some(end)) = (paths.palm.first(), paths.palm.last()) {
        chart.draw_series([Circle::new(point(start), 5, palm_colour.filled())])?;
        chart.draw_series([Cross::new(point(end), 6, palm_colour.stroke_width(2))])?;
    }
    if let Some(ball) = paths.ball.first() {
        chart.draw_series([Circle::new(point(ball), 8, ball_colour.filled())])?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The report's figure: each sweep's best and mean fitness per generation as mean ± sd bands
/// over its seeds, as SVG or PNG by `out`'s extension.
pub fn draw_sweeps(sweeps: &[Sweep], out: &Path) -> anyhow::Result<()> {
    let size = (1000, 800);
    let drawn = match ImageFormat::of(out)? {
        ImageFormat::Svg => draw_sweeps_on(SVGBackend::new(out, size).into_drawing_area(), sweeps),
        ImageFormat::Png => {
            draw_sweeps_on(BitMapBackend::new(out, size).into_drawing_area(), sweeps)
        }
    };
    drawn.map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", out.display()))
}

fn draw_sweeps_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    sweeps: &[Sweep],
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    register_fonts();
    root.fill(&WHITE)?;
    let longest = sweeps
        .iter()
        .flat_map(|s| s.runs.iter().map(|r| r.best.len()))
        .max()
        .unwrap_or(0) as u32;
    let x_max = longest.max(2) - 1;
    let finite = |v: f64| v.is_finite() && v.abs() <= 1e9;
    let (top, bottom) = root.split_vertically(400);
    for (area, title, value) in [
        (
            &top,
            "best fitness per generation: mean +/- sd over seeds (ticks: trial count rose)",
            (|r: &SeedRun| r.best.as_slice()) as fn(&SeedRun) -> &[f64],
        ),
        (
            &bottom,
            "mean fitness per generation: mean +/- sd over seeds",
            |r: &SeedRun| r.mean.as_slice(),
        ),
    ] {
        let bands: Vec<Vec<Spread>> = sweeps.iter().map(|s| s.band(value)).collect();
        let lo = bands
            .iter()
            .flatten()
            .map(|s| s.mean - s.sd)
            .filter(|v| finite(*v))
            .fold(0.0f64, f64::min);
        let hi = bands
            .iter()
            .flatten()
            .map(|s| s.mean + s.sd)
            .filter(|v| finite(*v))
            .fold(0.0f64, f64::max)
            .max(1e-3)
            * 1.05;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0u32..x_max, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("generation")
            .y_desc("fitness")
            .draw()?;
        for (k, (sweep, band)) in sweeps.iter().zip(&bands).enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let points: Vec<(u32, Spread)> = band
                .iter()
                .enumerate()
                .map(|(g, s)| (g as u32, *s))
                .filter(|(_, s)| finite(s.mean) && finite(s.sd))
                .collect();
            let mut outline: Vec<(u32, f64)> =
                points.iter().map(|(g, s)| (*g, s.mean + s.sd)).collect();
            outline.extend(points.iter().rev().map(|(g, s)| (*g, s.mean - s.sd)));
            if outline.len() >= 3 {
                chart.draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.2).filled(),
                )))?;
            }
            // The trial-count rises of every seed, as ticks along the bottom in the sweep's colour.
            for run in &sweep.runs {
                for &g in &run.rises {
                    chart.draw_series(LineSeries::new(
                        [(g, lo), (g, lo + (hi - lo) * 0.06)],
                        colour.stroke_width(2),
                    ))?;
                }
            }
            let label = format!("{} ({} seeds)", sweep.label, sweep.runs.len());
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|(g, s)| (*g, s.mean)),
                    colour.stroke_width(2),
                ))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_font_parses() {
        let bytes = include_bytes!("../assets/fonts/DejaVuSans-subset.ttf");
        assert!(plotters::style::register_font("kinevo-test", FontStyle::Normal, bytes).is_ok());
    }

    /// A plot of any history finishes: non-finite values (which a history can no longer hold,
    /// but a hand-edited one might) are left out rather than stretching an axis to infinity.
    #[test]
    fn a_history_with_non_finite_values_is_drawn() {
        let record = |generation: u32, best: f64, mean: f64| GenerationRecord {
            generation,
            trials_per_individual: 4,
            placement_seeds: vec![],
            mutation_rate: 0.0,
            best_fitness: best,
            mean_fitness: mean,
            worst_fitness: -best,
            component_names: vec!["dist".into()],
            component_means: vec![mean],
            failed_trials: 0,
            teaching: None,
            individuals: vec![],
        };
        let history = vec![
            record(0, 0.5, 0.2),
            record(1, f64::INFINITY, f64::NAN),
            record(2, 1e308, 0.3),
        ];
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("fitness.svg");
        // A hang fails the test instead of stalling the suite.
        let (done, finished) = std::sync::mpsc::channel();
        let path = out.clone();
        std::thread::spawn(move || {
            done.send(draw_history(&history, &path).map_err(|e| e.to_string()))
        });
        let drawn = finished
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("the plot finished within 60 s");
        drawn.unwrap();
        assert!(std::fs::read_to_string(&out).unwrap().contains("</svg>"));
    }

    #[test]
    fn the_format_follows_the_extension() {
        assert_eq!(
            ImageFormat::of(Path::new("a/fitness.SVG")).unwrap(),
            ImageFormat::Svg
        );
        assert_eq!(
            ImageFormat::of(Path::new("fitness.png")).unwrap(),
            ImageFormat::Png
        );
        assert!(ImageFormat::of(Path::new("fitness.pdf")).is_err());
    }
}
