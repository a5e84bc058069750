//! A dataset's keypoint metric ([`KeypointMetric`]) behind one type: COCO's, CrowdPose's or
//! COCO-WholeBody's, its ground truth loaded once, scoring any number of result sets.

use std::path::Path;

use super::crowdpose::{CrowdPoseEvaluator, CrowdPoseStats};
use super::wholebody::WholebodyEvaluator;
use super::{KeypointEvalParams, KeypointEvaluator, KeypointStats};
use crate::Result;
use crate::annotation::CocoKeypointResult;
use crate::metadata::KeypointMetric;

/// One of the keypoint metrics, ready to score.
pub enum MetricEvaluator {
    /// pycocotools' keypoint AP/AR.
    Coco(KeypointEvaluator),
    /// xtcocotools' `keypoints_crowd`.
    CrowdPose(CrowdPoseEvaluator),
    /// openpifpaf's `WholebodyMetric`.
    Wholebody(WholebodyEvaluator),
}

/// A metric's numbers (openpifpaf's `stats`), their names (its `text_labels`) and the table
/// as pycocotools prints it.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricStats {
    /// The numbers.
    pub stats: Vec<f64>,
    /// Their names, e.g. `AP`, `AP50`.
    pub names: &'static [&'static str],
    /// The summary table.
    pub table: String,
}

impl MetricStats {
    /// The stat called `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.names.iter().position(|&n| n == name).map(|i| self.stats[i])
    }
}

impl MetricEvaluator {
    /// Loads `ground_truth` for `metric`. openpifpaf's `WholebodyMetric` scores every image of
    /// the file, so `params.image_ids` is not applied to it.
    pub fn new(metric: KeypointMetric, ground_truth: &Path, params: &KeypointEvalParams) -> Result<Self> {
        Ok(match metric {
            KeypointMetric::Coco => Self::Coco(KeypointEvaluator::new(ground_truth, params)?),
            KeypointMetric::CrowdPose => Self::CrowdPose(CrowdPoseEvaluator::new(ground_truth, params)?),
            KeypointMetric::Wholebody => Self::Wholebody(WholebodyEvaluator::new(
                ground_truth,
                &KeypointEvalParams { image_ids: None, ..params.clone() },
            )?),
        })
    }

    /// Scores `results`.
    pub fn evaluate(&self, results: &[CocoKeypointResult]) -> Result<MetricStats> {
        Ok(match self {
            Self::Coco(metric) => {
                let stats = metric.evaluate(results)?;
                MetricStats { stats: stats.stats.to_vec(), names: &KeypointStats::NAMES, table: stats.to_string() }
            }
            Self::Wholebody(metric) => {
                let stats = metric.evaluate(results)?;
                MetricStats { stats: stats.stats.to_vec(), names: &KeypointStats::NAMES, table: stats.to_string() }
            }
            Self::CrowdPose(metric) => {
                let stats = metric.evaluate(results)?;
                MetricStats { stats: stats.stats.to_vec(), names: &CrowdPoseStats::NAMES, table: stats.to_string() }
            }
        })
    }
}
