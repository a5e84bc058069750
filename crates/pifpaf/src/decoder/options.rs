//! The decoder's options by openpifpaf's names (`--seed-threshold`, `--caf-th`,
//! `--force-complete-pose`, ...) and their resolution into a [`CifCafConfig`] as openpifpaf's
//! `decoder.configure` does it: the one place that maps them, for the command line, the Python
//! keyword arguments and the server's query strings alike.
//!
//! The options deserialize from any serde format by their names with underscores
//! (`seed_threshold`), every one optional, an unknown name refused:
//!
//! ```
//! use pifpaf::decoder::DecoderOptions;
//!
//! let options: DecoderOptions = serde_json::from_str(r#"{"seed_threshold": 0.5, "force_complete_pose": true}"#)?;
//! let config = options.config();
//! assert_eq!(config.seeds.threshold, 0.5);
//! assert_eq!(config.nms.instance_threshold, 0.0);
//! assert!(serde_json::from_str::<DecoderOptions>(r#"{"seed_treshold": 0.5}"#).is_err());
//! # Ok::<(), serde_json::Error>(())
//! ```

use serde::{Deserialize, Serialize};

use super::{CifCafConfig, ConnectionMethod};

/// openpifpaf's decoder options, with its defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecoderOptions {
    /// Complete every pose: grow through weak associations, then fill what is missing.
    pub force_complete_pose: bool,
    /// CAF threshold of force-complete (0.001).
    pub force_complete_caf_th: f64,
    /// How associations become keypoints.
    pub connection_method: ConnectionMethod,
    /// Minimum seed score (0.2).
    pub seed_threshold: f64,
    /// Minimum mean keypoint score of a pose (`None`: 0.15, or 0 with force-complete).
    pub instance_threshold: Option<f64>,
    /// Minimum keypoint score (0.15; 0 with force-complete).
    pub keypoint_threshold: f64,
    /// Minimum keypoint score relative to its source keypoint (0.5; 0 with force-complete).
    pub keypoint_threshold_rel: f64,
    /// CIF threshold of the high-resolution map (0.3).
    pub cif_th: f64,
    /// CAF threshold (0.3).
    pub caf_th: f64,
    /// Take connections in the order they are found instead of by score.
    pub greedy: bool,
    /// Skip the reverse match of connections (openpifpaf 0.13.11 accepts it and its C++
    /// decoder ignores it; here it takes effect).
    pub no_reverse_match: bool,
    /// Ablation: seeds only at 3x3 maxima of the CIF confidence.
    pub ablation_cifseeds_nms: bool,
    /// Ablation: seeds not rescored with the high-resolution map.
    pub ablation_cifseeds_no_rescore: bool,
    /// Ablation: associations not rescored with the high-resolution map.
    pub ablation_caf_no_rescore: bool,
}

impl Default for DecoderOptions {
    fn default() -> Self {
        let config = CifCafConfig::default();
        Self {
            force_complete_pose: false,
            force_complete_caf_th: 0.001,
            connection_method: config.grow.connection_method,
            seed_threshold: config.seeds.threshold,
            instance_threshold: None,
            keypoint_threshold: config.grow.keypoint_threshold,
            keypoint_threshold_rel: config.grow.keypoint_threshold_rel,
            cif_th: config.cif_hr.threshold,
            caf_th: config.caf.threshold,
            greedy: config.grow.greedy,
            no_reverse_match: !config.grow.reverse_match,
            ablation_cifseeds_nms: config.seeds.nms,
            ablation_cifseeds_no_rescore: !config.seeds.rescore,
            ablation_caf_no_rescore: !config.caf.rescore,
        }
    }
}

impl DecoderOptions {
    /// The decoder configuration these options describe, resolved as openpifpaf's `configure`:
    /// force-complete zeroes the keypoint and instance thresholds, an explicit instance
    /// threshold wins over both. Ranges are checked by [`CifCafConfig::validated`].
    pub fn config(&self) -> CifCafConfig {
        let mut config = CifCafConfig::default();
        config.cif_hr.threshold = self.cif_th;
        config.seeds.threshold = self.seed_threshold;
        config.seeds.nms = self.ablation_cifseeds_nms;
        config.seeds.rescore = !self.ablation_cifseeds_no_rescore;
        config.caf.threshold = self.caf_th;
        config.caf.rescore = !self.ablation_caf_no_rescore;
        config.grow.keypoint_threshold = self.keypoint_threshold;
        config.grow.keypoint_threshold_rel = self.keypoint_threshold_rel;
        config.nms.keypoint_threshold = self.keypoint_threshold;
        config.grow.greedy = self.greedy;
        config.grow.reverse_match = !self.no_reverse_match;
        config.grow.connection_method = self.connection_method;
        if self.force_complete_pose {
            config = config.with_force_complete(self.force_complete_caf_th);
        }
        if let Some(threshold) = self.instance_threshold {
            config.nms.instance_threshold = threshold;
        }
        config
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_the_decoders() {
        assert_eq!(DecoderOptions::default().config(), CifCafConfig::default());
    }

    #[test]
    fn an_instance_threshold_wins_over_force_complete() {
        let options = DecoderOptions { force_complete_pose: true, instance_threshold: Some(0.2), ..Default::default() };
        let config = options.config();
        assert_eq!(config.force_complete, Some(0.001));
        assert_eq!(config.grow.keypoint_threshold, 0.0);
        assert_eq!(config.nms.instance_threshold, 0.2);
    }

    #[test]
    fn names_and_values_are_checked() {
        let method: DecoderOptions = serde_json::from_str(r#"{"connection_method": "max"}"#).unwrap();
        assert_eq!(method.config().grow.connection_method, ConnectionMethod::Max);
        for bad in [r#"{"connection_method": "best"}"#, r#"{"caf_th": "high"}"#, r#"{"cif_threshold": 0.1}"#] {
            assert!(serde_json::from_str::<DecoderOptions>(bad).is_err(), "{bad}");
        }
    }
}
