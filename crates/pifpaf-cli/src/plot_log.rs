//! `pifpaf plot-log`: the loss curves of training logs (`OUT.log`, JSON lines as `pifpaf train`
//! and openpifpaf write them) drawn to a PNG, as openpifpaf's `python -m openpifpaf.logs`
//! plots them: the training loss of every step, the training and validation loss of every
//! epoch, each field's loss per epoch (the `config` line's `field_names`), and the learning
//! rate. Several logs share the panels, one colour each.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use pifpaf::logs::TrainingCurves;
use plotters::prelude::*;

/// Plot the loss curves of training logs to a PNG.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Training logs (`OUT.log` of `pifpaf train`, or openpifpaf's).
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// The PNG to write [default: the first log's path with `.png` added].
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// A TrueType font for the labels [default: DejaVu Sans or Liberation Sans where Debian
    /// installs them].
    #[arg(long)]
    font: Option<PathBuf>,
}

/// Fonts tried for the labels when `--font` is not given.
const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// One panel: a title and each log's curve (its name and points).
struct Panel<'a> {
    title: String,
    curves: Vec<(&'a str, &'a [(f64, f64)])>,
}

/// `pifpaf plot-log`.
pub fn run(args: &Args) -> Result<()> {
    let logs = args.logs.iter().map(|p| TrainingCurves::read(p)).collect::<pifpaf::Result<Vec<_>>>()?;
    let output = args.output.clone().unwrap_or_else(|| {
        let mut name = args.logs[0].clone().into_os_string();
        name.push(".png");
        name.into()
    });
    let labels = register_font(args.font.as_deref())?;
    let mut panels = vec![
        Panel {
            title: "training loss per step".into(),
            curves: logs.iter().map(|c| (c.name.as_str(), &c.step_loss[..])).collect(),
        },
        Panel {
            title: "training loss per epoch".into(),
            curves: logs.iter().map(|c| (c.name.as_str(), &c.train_epoch[..])).collect(),
        },
        Panel {
            title: "validation loss per epoch".into(),
            curves: logs.iter().map(|c| (c.name.as_str(), &c.val_epoch[..])).collect(),
        },
        Panel { title: "learning rate".into(), curves: logs.iter().map(|c| (c.name.as_str(), &c.lr[..])).collect() },
    ];
    let mut field_names: Vec<&str> = Vec::new();
    for log in &logs {
        for (name, _) in &log.fields {
            if !field_names.contains(&name.as_str()) {
                field_names.push(name);
            }
        }
    }
    for field in field_names {
        let curves = logs
            .iter()
            .filter_map(|c| c.fields.iter().find(|(n, _)| n == field).map(|(_, points)| (c.name.as_str(), &points[..])))
            .collect();
        panels.push(Panel { title: format!("{field} per epoch"), curves });
    }
    panels.retain(|p| p.curves.iter().any(|(_, points)| !points.is_empty()));
    draw(&output, &panels, labels).map_err(|e| anyhow!("{}: {e}", output.display()))?;
    tracing::info!("wrote {}", output.display());
    Ok(())
}

/// Registers `font` (or the first of [`FONTS`] that exists) for the labels; `false` when there
/// is none, and the plot goes without text.
fn register_font(font: Option<&Path>) -> Result<bool> {
    let path = match font {
        Some(path) => path.to_path_buf(),
        None => match FONTS.iter().map(PathBuf::from).find(|p| p.is_file()) {
            Some(path) => path,
            None => {
                tracing::warn!("no font found (give one with --font): the plot has no labels");
                return Ok(false);
            }
        },
    };
    let bytes = std::fs::read(&path).with_context(|| format!("{}", path.display()))?;
    // plotters keeps registered fonts for the whole process
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow!("{}: not a TrueType font", path.display()))?;
    Ok(true)
}

/// The panels in a grid of two columns, 640 x 360 pixels each.
fn draw(output: &Path, panels: &[Panel<'_>], labels: bool) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let rows = panels.len().div_ceil(2).max(1) as u32;
    let root = BitMapBackend::new(output, (1280, 360 * rows)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows as usize, 2));
    for (panel, area) in panels.iter().zip(areas) {
        let points = panel.curves.iter().flat_map(|(_, p)| p.iter());
        let (x0, x1, y0, y1) = points
            .fold((f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY), |b, &(x, y)| {
                (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y))
            });
        let mut builder = ChartBuilder::on(&area);
        builder.margin(12);
        if labels {
            builder.caption(&panel.title, ("sans-serif", 18)).x_label_area_size(30).y_label_area_size(70);
        }
        let mut chart = builder.build_cartesian_2d(axis_range(x0, x1), axis_range(y0, y1))?;
        let mut mesh = chart.configure_mesh();
        if labels {
            mesh.x_desc("epoch");
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw()?;
        for (k, (name, points)) in panel.curves.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            let series = chart.draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))?;
            if labels {
                series.label(*name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
            }
        }
        if labels {
            chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        }
    }
    root.present()?;
    Ok(())
}

/// The range of an axis over values from `lo` to `hi` (finite), padded by 5% (a single value:
/// by 5% of it, at least 0.5). Values beyond a quarter of `f64::MAX` are clamped to it, so that
/// the range's span is finite (plotters loops without end on an infinite one).
fn axis_range(lo: f64, hi: f64) -> std::ops::Range<f64> {
    let limit = f64::MAX / 4.0;
    let (lo, hi) = (lo.clamp(-limit, limit), hi.clamp(-limit, limit));
    let span = hi - lo;
    let pad = if span > 0.0 { span * 0.05 } else { (lo.abs() * 0.05).max(0.5) };
    (lo - pad)..(hi + pad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_are_padded_and_finite() {
        assert_eq!(axis_range(0.0, 10.0), -0.5..10.5);
        assert_eq!(axis_range(100.0, 100.0), 95.0..105.0);
        assert_eq!(axis_range(0.0, 0.0), -0.5..0.5);
        let huge = axis_range(-f64::MAX, f64::MAX);
        assert!(huge.start < -1e307 && huge.end > 1e307 && (huge.end - huge.start).is_finite(), "{huge:?}");
    }

    #[test]
    fn extreme_values_are_drawn() {
        let dir = tempfile::Builder::new().prefix("pifpaf-plot-log-").tempdir().unwrap();
        let log = dir.path().join("extreme.log");
        let lines = [
            r#"{"type": "train", "epoch": -1e308, "loss": 1.7e308, "lr": 1e-320}"#,
            r#"{"type": "train", "epoch": 1e308, "loss": -1.7e308, "lr": 5e-324}"#,
            r#"{"type": "train-epoch", "epoch": 3, "loss": 1e300}"#,
            r#"{"type": "val-epoch", "epoch": 3, "loss": 1e300}"#,
        ];
        std::fs::write(&log, lines.join("\n")).unwrap();
        let png = dir.path().join("extreme.png");
        let args = Args { logs: vec![log], output: Some(png.clone()), font: None };
        run(&args).unwrap();
        assert!(pifpaf::preprocess::read_image(&png).is_ok());
    }
}
