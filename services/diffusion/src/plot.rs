//! The MSD plots: `msd.png` (MSD in dB against iteration, one line per scheme) and, for the
//! frontier scenarios, `msd_vs_bits.png` (against the payload bits a node has sent).
//!
//! Text is drawn with DejaVu Sans embedded in the binary (crate `dejavu`, plotters' `ab_glyph`
//! backend), so plotting needs no system fonts or fontconfig.

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow};
use diffusion_estimator::sim::{SimOutput, db};
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &str = "sans-serif";

/// Matplotlib's "tab10" colours: distinct and readable on white.
const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| anyhow!("the embedded font is invalid"));
    });
    result
}

/// Writes the plot of `output` to `path`.
pub fn msd_png(path: &Path, title: &str, output: &SimOutput) -> Result<()> {
    register_font()?;
    let (curves, lo, hi) = db_curves(output);
    let iterations = output.iterations.max(2) as f64;

    let root = BitMapBackend::new(path, (1200, 750)).into_drawing_area();
    let draw = |e: DrawingAreaErrorKind<_>| anyhow!("cannot draw {}: {e}", path.display());
    root.fill(&WHITE).map_err(draw)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{title}: network MSD, {} trials", output.trials),
            (FONT, 26),
        )
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(1.0..iterations, lo..hi)
        .map_err(draw)?;
    mesh(&mut chart, "iteration", &|x| format!("{x:.0}")).map_err(draw)?;
    let stride = stride(&curves);
    for (i, (label, curve)) in output.labels.iter().zip(&curves).enumerate() {
        let points = curve
            .iter()
            .enumerate()
            .step_by(stride)
            .filter(|(_, y)| y.is_finite())
            .map(|(t, &y)| ((t + 1) as f64, y.clamp(lo, hi)));
        line(&mut chart, i, label, points).map_err(draw)?;
    }
    legend(&mut chart).map_err(draw)?;
    root.present().map_err(draw)?;
    Ok(())
}

/// Writes the frontier plot: each scheme's network MSD against the payload bits one node has
/// sent (`bits[s][t - 1]` after iteration `t`, log scale), with `full`'s steady state + 1 dB as
/// a dashed line when known. Schemes that send nothing are left out (no point on a log axis).
pub fn msd_vs_bits_png(
    path: &Path,
    title: &str,
    output: &SimOutput,
    bits: &[Vec<f64>],
    full_steady_state_db: Option<f64>,
) -> Result<()> {
    register_font()?;
    let (curves, lo, hi) = db_curves(output);
    let max_bits = bits
        .iter()
        .filter_map(|b| b.last().copied())
        .fold(10.0_f64, f64::max);
    let root = BitMapBackend::new(path, (1200, 750)).into_drawing_area();
    let draw = |e: DrawingAreaErrorKind<_>| anyhow!("cannot draw {}: {e}", path.display());
    root.fill(&WHITE).map_err(draw)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{title}: network MSD against payload bits per node, {} trials",
                output.trials
            ),
            (FONT, 26),
        )
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d((1.0..max_bits).log_scale(), lo..hi)
        .map_err(draw)?;
    mesh(&mut chart, "payload bits sent per node (log scale)", &|x| {
        format!("{x:.0e}")
    })
    .map_err(draw)?;
    let stride = stride(&curves);
    for (i, ((label, curve), b)) in output.labels.iter().zip(&curves).zip(bits).enumerate() {
        if b.last().is_none_or(|&x| x <= 0.0) {
            continue;
        }
        let points = curve
            .iter()
            .zip(b)
            .step_by(stride)
            .filter(|(y, x)| y.is_finite() && **x >= 1.0)
            .map(|(&y, &x)| (x, y.clamp(lo, hi)));
        line(&mut chart, i, label, points).map_err(draw)?;
    }
    if let Some(level) = full_steady_state_db {
        let y = level + 1.0;
        let dashes = (0..60).map(|i| {
            let x0 = max_bits.powf(i as f64 / 60.0);
            let x1 = max_bits.powf((i as f64 + 0.5) / 60.0);
            PathElement::new(vec![(x0, y), (x1, y)], BLACK.stroke_width(1))
        });
        chart
            .draw_series(dashes)
            .map_err(draw)?
            .label("full steady state + 1 dB")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(1)));
    }
    legend(&mut chart).map_err(draw)?;
    root.present().map_err(draw)?;
    Ok(())
}

/// The curves of `output` in dB, and the y range that holds every finite value (1 dB margin).
fn db_curves(output: &SimOutput) -> (Vec<Vec<f64>>, f64, f64) {
    let curves: Vec<Vec<f64>> = output
        .msd
        .iter()
        .map(|c| c.iter().map(|&x| db(x)).collect())
        .collect();
    let finite = curves.iter().flatten().copied().filter(|x| x.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
        (lo.min(x), hi.max(x))
    });
    if lo.is_finite() {
        (curves, lo.floor() - 1.0, hi.ceil() + 1.0)
    } else {
        (curves, -40.0, 10.0)
    }
}

/// Long runs are thinned to at most ~4000 points per line (the curve shape is unchanged).
fn stride(curves: &[Vec<f64>]) -> usize {
    (curves.first().map_or(1, Vec::len) / 4000).max(1)
}

/// The axes and grid, the y axis in dB; `x_desc` and `x_label` name and format the x axis.
fn mesh<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    x_desc: &str,
    x_label: &dyn Fn(&f64) -> String,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .x_label_formatter(x_label)
        .y_label_formatter(&|y| format!("{y:.0}"))
        .y_desc("MSD (dB)")
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()
}

/// Scheme `i`'s line, in its colour, with its legend entry.
fn line<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    i: usize,
    label: &str,
    points: impl Iterator<Item = (f64, f64)>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let color = COLORS[i % COLORS.len()];
    chart
        .draw_series(LineSeries::new(points, color.stroke_width(2)))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3)));
    Ok(())
}

/// The legend, upper right, on a translucent white box.
fn legend<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
}
