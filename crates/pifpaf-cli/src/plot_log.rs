//! `pifpaf plot-log`: the loss curves of training logs (`OUT.log`, JSON lines as `pifpaf train`
//! and openpifpaf write them) drawn to a PNG, as openpifpaf's `python -m openpifpaf.logs`
//! plots them: the training loss of every step, the training and validation loss of every
//! epoch, each field's loss per epoch (the `config` line's `field_names`), and the learning
//! rate. Several logs share the panels, one colour each.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;
use serde_json::Value;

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

/// One log's curves.
#[derive(Debug, Default, Clone, PartialEq)]
struct Curves {
    name: String,
    /// Training loss per optimizer step (x: epochs, fractional).
    step_loss: Vec<(f64, f64)>,
    /// Learning rate per step.
    lr: Vec<(f64, f64)>,
    /// Training and validation loss per epoch.
    train_epoch: Vec<(f64, f64)>,
    val_epoch: Vec<(f64, f64)>,
    /// Per field: its name and its training loss per epoch (the mean of its steps').
    fields: Vec<(String, Vec<(f64, f64)>)>,
}

impl Curves {
    /// Reads the JSON lines of `path`; lines that are not JSON objects (openpifpaf's logs mix
    /// in other output) are skipped, as are lines of other types.
    fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
        let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        let mut curves = Curves { name, ..Default::default() };
        let mut epoch_sums: Vec<(f64, Vec<f64>, usize)> = Vec::new();
        for line in text.lines() {
            let Ok(Value::Object(entry)) = serde_json::from_str::<Value>(line) else { continue };
            // openpifpaf nests its entries in the logger's `message`
            let entry = match entry.get("message") {
                Some(Value::Object(message)) => message.clone(),
                _ => entry,
            };
            let number = |key: &str| entry.get(key).and_then(Value::as_f64).filter(|v| v.is_finite());
            match entry.get("type").and_then(Value::as_str) {
                Some("config") => {
                    if let Some(Value::Array(names)) = entry.get("field_names") {
                        let names = names.iter().map(|n| n.as_str().unwrap_or("?").to_owned());
                        curves.fields = names.map(|n| (n, Vec::new())).collect();
                    }
                }
                Some("train") => {
                    let (Some(epoch), Some(loss)) = (number("epoch"), number("loss")) else { continue };
                    let progress = match (number("batch"), number("n_batches")) {
                        (Some(batch), Some(n)) if n > 0.0 => epoch + batch / n,
                        _ => epoch,
                    };
                    curves.step_loss.push((progress, loss));
                    if let Some(lr) = number("lr") {
                        curves.lr.push((progress, lr));
                    }
                    let heads: Vec<f64> = match entry.get("head_losses") {
                        Some(Value::Array(h)) => h.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect(),
                        _ => Vec::new(),
                    };
                    match epoch_sums.last_mut() {
                        Some((e, sums, n)) if *e == epoch && sums.len() == heads.len() => {
                            sums.iter_mut().zip(&heads).for_each(|(s, h)| *s += h);
                            *n += 1;
                        }
                        _ => epoch_sums.push((epoch, heads, 1)),
                    }
                }
                Some("train-epoch") => {
                    if let (Some(epoch), Some(loss)) = (number("epoch"), number("loss")) {
                        curves.train_epoch.push((epoch, loss));
                    }
                }
                Some("val-epoch") => {
                    if let (Some(epoch), Some(loss)) = (number("epoch"), number("loss")) {
                        curves.val_epoch.push((epoch, loss));
                    }
                }
                _ => {}
            }
        }
        for (epoch, sums, n) in epoch_sums {
            for ((_, curve), sum) in curves.fields.iter_mut().zip(sums) {
                let mean = sum / n as f64;
                if mean.is_finite() {
                    curve.push((epoch + 1.0, mean));
                }
            }
        }
        if curves.step_loss.is_empty() && curves.train_epoch.is_empty() {
            bail!("{}: no training entries (JSON lines of type \"train\" or \"train-epoch\")", path.display());
        }
        Ok(curves)
    }
}

/// One panel: a title and each log's curve (its name and points).
struct Panel<'a> {
    title: String,
    curves: Vec<(&'a str, &'a [(f64, f64)])>,
}

/// `pifpaf plot-log`.
pub fn run(args: &Args) -> Result<()> {
    let logs = args.logs.iter().map(|p| Curves::read(p)).collect::<Result<Vec<_>>>()?;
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
        let pad = |lo: f64, hi: f64| if hi > lo { ((hi - lo) * 0.05, 0.0) } else { (0.5, 0.5) };
        let (px, ex) = pad(x0, x1);
        let (py, ey) = pad(y0, y1);
        let mut builder = ChartBuilder::on(&area);
        builder.margin(12);
        if labels {
            builder.caption(&panel.title, ("sans-serif", 18)).x_label_area_size(30).y_label_area_size(70);
        }
        let mut chart = builder.build_cartesian_2d((x0 - px - ex)..(x1 + px + ex), (y0 - py - ey)..(y1 + py + ey))?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logs_become_curves_per_step_epoch_and_field() {
        let dir = std::env::temp_dir().join(format!("pifpaf-plot-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("run.log");
        let lines = [
            r#"{"type": "config", "field_names": ["cocokp.cif.c", "cocokp.caf.c"]}"#,
            "not json",
            r#"{"type": "train", "epoch": 0, "batch": 0, "n_batches": 2, "loss": 4.0, "lr": 0.001, "head_losses": [3.0, 1.0]}"#,
            r#"{"type": "train", "epoch": 0, "batch": 1, "n_batches": 2, "loss": 2.0, "lr": 0.001, "head_losses": [1.0, 1.0]}"#,
            r#"{"type": "train-epoch", "epoch": 1, "loss": 3.0}"#,
            r#"{"type": "val-epoch", "epoch": 1, "loss": 3.5}"#,
        ];
        std::fs::write(&log, lines.join("\n")).unwrap();
        let curves = Curves::read(&log).unwrap();
        assert_eq!(curves.step_loss, [(0.0, 4.0), (0.5, 2.0)]);
        assert_eq!(curves.lr, [(0.0, 0.001), (0.5, 0.001)]);
        assert_eq!((curves.train_epoch.clone(), curves.val_epoch.clone()), (vec![(1.0, 3.0)], vec![(1.0, 3.5)]));
        assert_eq!(
            curves.fields,
            [("cocokp.cif.c".to_owned(), vec![(1.0, 2.0)]), ("cocokp.caf.c".to_owned(), vec![(1.0, 1.0)])]
        );

        let empty = dir.join("empty.log");
        std::fs::write(&empty, "{}\n").unwrap();
        let error = Curves::read(&empty).unwrap_err().to_string();
        assert!(error.contains("empty.log") && error.contains("no training entries"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
