//! Training logs (`OUT.log`: JSON lines as `pifpaf train` and openpifpaf write them) read into
//! the curves openpifpaf's `python -m openpifpaf.logs` plots, and `pifpaf plot-log` draws: the
//! training loss of every step, the training and validation loss of every epoch, each field's
//! loss per epoch (the `config` line's `field_names`), and the learning rate.
//!
//! A log is untrusted input: it is read up to [`limits::MAX_LOG_BYTES`], lines longer than
//! [`limits::MAX_LOG_LINE_BYTES`] are skipped, and every point is finite.

use std::path::Path;

use serde_json::{Map, Value};

use crate::{Error, Result, limits};

/// One log's curves; each point is (epoch, value), the epoch fractional within an epoch's
/// steps.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct TrainingCurves {
    /// The log's file name.
    pub name: String,
    /// Training loss per optimizer step.
    pub step_loss: Vec<(f64, f64)>,
    /// Learning rate per step.
    pub lr: Vec<(f64, f64)>,
    /// Training loss per epoch.
    pub train_epoch: Vec<(f64, f64)>,
    /// Validation loss per epoch.
    pub val_epoch: Vec<(f64, f64)>,
    /// Per field: its name and its training loss per epoch (the mean of its steps').
    pub fields: Vec<(String, Vec<(f64, f64)>)>,
}

/// The head losses of a run of consecutive `train` lines of one epoch.
struct EpochSums {
    epoch: f64,
    sums: Vec<f64>,
    steps: usize,
}

impl TrainingCurves {
    /// Reads the JSON lines of `path`. Lines that are not JSON objects (openpifpaf's logs mix
    /// in other output) are skipped, as are lines of other types and entries without a finite
    /// epoch and loss; openpifpaf's entries nested in the logger's `message` are read too.
    ///
    /// # Errors
    ///
    /// The file cannot be read, is not UTF-8, is larger than [`limits::MAX_LOG_BYTES`] or has
    /// no training entries.
    pub fn read(path: &Path) -> Result<Self> {
        let text = limits::read_to_string(path, limits::MAX_LOG_BYTES)?;
        let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        let mut curves = Self { name, ..Self::default() };
        let mut epochs: Vec<EpochSums> = Vec::new();
        for line in text.lines().filter(|line| line.len() <= limits::MAX_LOG_LINE_BYTES) {
            let Ok(Value::Object(entry)) = serde_json::from_str::<Value>(line) else { continue };
            let entry = match entry.get("message") {
                Some(Value::Object(message)) => message,
                _ => &entry,
            };
            curves.add(entry, &mut epochs);
        }
        for EpochSums { epoch, sums, steps } in epochs {
            for ((_, curve), sum) in curves.fields.iter_mut().zip(sums) {
                push_finite(curve, epoch + 1.0, sum / steps as f64);
            }
        }
        if curves.step_loss.is_empty() && curves.train_epoch.is_empty() {
            return Err(Error::invalid(
                path.display().to_string(),
                "no training entries (JSON lines of type \"train\" or \"train-epoch\")",
            ));
        }
        Ok(curves)
    }

    /// Adds one log entry.
    fn add(&mut self, entry: &Map<String, Value>, epochs: &mut Vec<EpochSums>) {
        let number = |key: &str| entry.get(key).and_then(Value::as_f64).filter(|v| v.is_finite());
        let (epoch, loss) = (number("epoch"), number("loss"));
        match entry.get("type").and_then(Value::as_str) {
            Some("config") => {
                if let Some(Value::Array(names)) = entry.get("field_names") {
                    let names = names.iter().map(|n| n.as_str().unwrap_or("?").to_owned());
                    self.fields = names.map(|n| (n, Vec::new())).collect();
                }
            }
            Some("train") => {
                let (Some(epoch), Some(loss)) = (epoch, loss) else { return };
                let progress = match (number("batch"), number("n_batches")) {
                    (Some(batch), Some(n)) if n > 0.0 => epoch + batch / n,
                    _ => epoch,
                };
                if !progress.is_finite() {
                    return;
                }
                self.step_loss.push((progress, loss));
                push_finite(&mut self.lr, progress, number("lr").unwrap_or(f64::NAN));
                // only the heads of named fields are kept
                let heads: Vec<f64> = match entry.get("head_losses") {
                    Some(Value::Array(h)) => {
                        h.iter().take(self.fields.len()).map(|v| v.as_f64().unwrap_or(f64::NAN)).collect()
                    }
                    _ => Vec::new(),
                };
                match epochs.last_mut() {
                    Some(last) if last.epoch == epoch && last.sums.len() == heads.len() => {
                        last.sums.iter_mut().zip(&heads).for_each(|(s, h)| *s += h);
                        last.steps += 1;
                    }
                    _ => epochs.push(EpochSums { epoch, sums: heads, steps: 1 }),
                }
            }
            Some("train-epoch") => {
                if let (Some(epoch), Some(loss)) = (epoch, loss) {
                    self.train_epoch.push((epoch, loss));
                }
            }
            Some("val-epoch") => {
                if let (Some(epoch), Some(loss)) = (epoch, loss) {
                    self.val_epoch.push((epoch, loss));
                }
            }
            _ => {}
        }
    }
}

/// Adds the point (`x`, `y`) to `curve` when both are finite.
fn push_finite(curve: &mut Vec<(f64, f64)>, x: f64, y: f64) {
    if x.is_finite() && y.is_finite() {
        curve.push((x, y));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log `name` in a fresh temp dir, removed when the returned guard drops.
    fn write_log(name: &str, lines: &[&str]) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::Builder::new().prefix(&format!("pifpaf-logs-{name}-")).tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, lines.join("\n")).unwrap();
        (dir, path)
    }

    #[test]
    fn logs_become_curves_per_step_epoch_and_field() {
        let (_log_dir, log) = write_log(
            "run.log",
            &[
                r#"{"type": "config", "field_names": ["cocokp.cif.c", "cocokp.caf.c"]}"#,
                "not json",
                r#"{"type": "train", "epoch": 0, "batch": 0, "n_batches": 2, "loss": 4.0, "lr": 0.001, "head_losses": [3.0, 1.0]}"#,
                r#"{"message": {"type": "train", "epoch": 0, "batch": 1, "n_batches": 2, "loss": 2.0, "lr": 0.001, "head_losses": [1.0, 1.0]}}"#,
                r#"{"type": "train-epoch", "epoch": 1, "loss": 3.0}"#,
                r#"{"type": "val-epoch", "epoch": 1, "loss": 3.5}"#,
            ],
        );
        let curves = TrainingCurves::read(&log).unwrap();
        assert_eq!(curves.name, "run.log");
        assert_eq!(curves.step_loss, [(0.0, 4.0), (0.5, 2.0)]);
        assert_eq!(curves.lr, [(0.0, 0.001), (0.5, 0.001)]);
        assert_eq!((curves.train_epoch.clone(), curves.val_epoch.clone()), (vec![(1.0, 3.0)], vec![(1.0, 3.5)]));
        assert_eq!(
            curves.fields,
            [("cocokp.cif.c".to_owned(), vec![(1.0, 2.0)]), ("cocokp.caf.c".to_owned(), vec![(1.0, 1.0)])]
        );

        let (_empty_dir, empty) = write_log("empty.log", &["{}"]);
        let error = TrainingCurves::read(&empty).unwrap_err().to_string();
        assert!(error.contains("empty.log") && error.contains("no training entries"), "{error}");
    }

    #[test]
    fn points_are_finite_and_heads_bounded_by_the_fields() {
        let long = format!(r#"{{"type": "train", "epoch": 0, "loss": 1.0, "pad": "{}"}}"#, "x".repeat(2 << 20));
        let (_log_dir, log) = write_log(
            "hostile.log",
            &[
                r#"{"type": "config", "field_names": ["a"]}"#,
                // batch / n_batches overflows, the step is skipped
                r#"{"type": "train", "epoch": 1, "batch": 1e308, "n_batches": 1e-308, "loss": 1.0}"#,
                r#"{"type": "train", "epoch": 1, "loss": 1e308, "lr": "x", "head_losses": [1e308, 5, 6, 7]}"#,
                r#"{"type": "train", "epoch": 1, "loss": 1.0, "head_losses": [1e308, 8]}"#,
                &long,
            ],
        );
        let curves = TrainingCurves::read(&log).unwrap();
        assert_eq!(curves.step_loss, [(1.0, 1e308), (1.0, 1.0)]);
        assert!(curves.lr.is_empty());
        // the sum of the heads overflows: no point
        assert_eq!(curves.fields, [("a".to_owned(), vec![])]);
    }
}
