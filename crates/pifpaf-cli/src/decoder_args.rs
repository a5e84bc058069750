//! The decoder's flags, named as openpifpaf's.

use clap::{Args, ValueEnum};
use pifpaf::decoder::{CifCafConfig, ConnectionMethod, DecoderOptions};

/// `--connection-method`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Method {
    /// Blend the two best associations (default).
    Blend,
    /// The best association alone.
    Max,
}

/// Decoder configuration flags.
#[derive(Debug, Clone, Args)]
pub struct DecoderArgs {
    /// Complete every pose: grow through weak associations, then fill what is missing.
    #[arg(long)]
    pub force_complete_pose: bool,
    /// CAF threshold for force-complete.
    #[arg(long, default_value_t = DecoderOptions::default().force_complete_caf_th)]
    pub force_complete_caf_th: f64,
    /// How associations become keypoints.
    #[arg(long, value_enum, default_value_t = Method::Blend)]
    pub connection_method: Method,
    /// Minimum seed score.
    #[arg(long, default_value_t = DecoderOptions::default().seed_threshold)]
    pub seed_threshold: f64,
    /// Minimum mean keypoint score of a pose (default 0.15; 0 with --force-complete-pose).
    #[arg(long)]
    pub instance_threshold: Option<f64>,
    /// Minimum keypoint score (0 with --force-complete-pose).
    #[arg(long, default_value_t = DecoderOptions::default().keypoint_threshold)]
    pub keypoint_threshold: f64,
    /// Minimum keypoint score relative to its source keypoint (0 with --force-complete-pose).
    #[arg(long, default_value_t = DecoderOptions::default().keypoint_threshold_rel)]
    pub keypoint_threshold_rel: f64,
    /// CIF threshold of the high-resolution map.
    #[arg(long, default_value_t = DecoderOptions::default().cif_th)]
    pub cif_th: f64,
    /// CAF threshold.
    #[arg(long, default_value_t = DecoderOptions::default().caf_th)]
    pub caf_th: f64,
    /// Take connections in the order they are found instead of by score.
    #[arg(long)]
    pub greedy: bool,
    /// Skip the reverse match of connections (openpifpaf 0.13.11 accepts this flag but its C++
    /// decoder ignores it; here it takes effect).
    #[arg(long = "no-reverse-match")]
    pub no_reverse_match: bool,
    /// Ablation: seeds only at 3x3 maxima of the CIF confidence.
    #[arg(long)]
    pub ablation_cifseeds_nms: bool,
    /// Ablation: seeds not rescored with the high-resolution map.
    #[arg(long)]
    pub ablation_cifseeds_no_rescore: bool,
    /// Ablation: associations not rescored with the high-resolution map.
    #[arg(long)]
    pub ablation_caf_no_rescore: bool,
}

impl DecoderArgs {
    /// The options these flags set.
    pub fn options(&self) -> DecoderOptions {
        DecoderOptions {
            force_complete_pose: self.force_complete_pose,
            force_complete_caf_th: self.force_complete_caf_th,
            connection_method: match self.connection_method {
                Method::Blend => ConnectionMethod::Blend,
                Method::Max => ConnectionMethod::Max,
            },
            seed_threshold: self.seed_threshold,
            instance_threshold: self.instance_threshold,
            keypoint_threshold: self.keypoint_threshold,
            keypoint_threshold_rel: self.keypoint_threshold_rel,
            cif_th: self.cif_th,
            caf_th: self.caf_th,
            greedy: self.greedy,
            no_reverse_match: self.no_reverse_match,
            ablation_cifseeds_nms: self.ablation_cifseeds_nms,
            ablation_cifseeds_no_rescore: self.ablation_cifseeds_no_rescore,
            ablation_caf_no_rescore: self.ablation_caf_no_rescore,
        }
    }

    /// The decoder configuration these flags describe ([`DecoderOptions::config`]).
    pub fn config(&self) -> CifCafConfig {
        self.options().config()
    }
}
