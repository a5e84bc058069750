//! openpifpaf.video's `--json-output`: one compact JSON object per frame and line,
//! `{"frame": N, "predictions": [...]}` with each pose in openpifpaf's annotation format and
//! its track id as `id_` (openpifpaf 0.13.11 `video.py` `main`, `Annotation.json_data`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::annotation::AnnotationJson;
use crate::tracking::TrackedPose;
use crate::{Error, Result};

/// One pose of a line: openpifpaf's annotation JSON and the track id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedPoseJson {
    /// `keypoints`, `bbox`, `score`, `category_id`.
    #[serde(flatten)]
    pub annotation: AnnotationJson,
    /// The track id, written only when it is set and not 0 (openpifpaf's `if id_:`).
    #[serde(rename = "id_", default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<u64>,
}

/// One line: a frame and its poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramePredictions {
    /// The 1-based frame number (openpifpaf's `frame_i`: the 0-based frame index plus one).
    pub frame: u64,
    /// The frame's poses.
    pub predictions: Vec<TrackedPoseJson>,
}

impl FramePredictions {
    /// The line of the frame with 0-based index `frame_index`; positions in original-image
    /// pixels.
    pub fn new(frame_index: u64, poses: &[TrackedPose]) -> Self {
        let predictions = poses
            .iter()
            .map(|pose| TrackedPoseJson {
                annotation: pose.annotation.to_json(),
                track_id: (pose.track_id != 0).then_some(pose.track_id),
            })
            .collect();
        Self { frame: frame_index + 1, predictions }
    }
}

/// Writes the lines of a video's frames to `PATH.partial` as they come, flushed per line, and
/// renames it to `PATH` on [`JsonLinesWriter::finish`]. Dropped unfinished, it leaves the
/// lines written so far in `PATH.partial`.
#[derive(Debug)]
pub struct JsonLinesWriter {
    out: BufWriter<File>,
    path: PathBuf,
    partial: PathBuf,
    lines: u64,
}

impl JsonLinesWriter {
    /// Starts the file `path`; an existing one is replaced only on `finish`.
    pub fn create(path: &Path) -> Result<Self> {
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        let file = File::create(&partial).map_err(|e| Error::io(&partial, e))?;
        Ok(Self { out: BufWriter::new(file), path: path.to_owned(), partial, lines: 0 })
    }

    /// Appends the line of the frame with 0-based index `frame_index`.
    pub fn write_frame(&mut self, frame_index: u64, poses: &[TrackedPose]) -> Result<()> {
        let line = FramePredictions::new(frame_index, poses);
        serde_json::to_writer(&mut self.out, &line).map_err(|e| Error::json(&self.partial, e))?;
        self.out.write_all(b"\n").and_then(|()| self.out.flush()).map_err(|e| Error::io(&self.partial, e))?;
        self.lines += 1;
        Ok(())
    }

    /// The lines written so far.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// Syncs the file and renames it into place.
    pub fn finish(self) -> Result<()> {
        let file = self.out.into_inner().map_err(|e| Error::io(&self.partial, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(&self.partial, e))?;
        std::fs::rename(&self.partial, &self.path).map_err(|e| Error::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotation::{Annotation, Keypoint};

    #[test]
    fn a_line_is_openpifpafs_frame_object() {
        let keypoints = vec![Keypoint { x: 1.0, y: 2.0, confidence: 0.5, scale: 1.0 }];
        let poses = [TrackedPose { track_id: 4, annotation: Annotation { keypoints, score: 0.5, category_id: 1 } }];
        let line = serde_json::to_string(&FramePredictions::new(0, &poses)).unwrap();
        assert_eq!(
            line,
            r#"{"frame":1,"predictions":[{"keypoints":[1.0,2.0,0.5],"bbox":[0.0,1.0,2.0,2.0],"score":0.5,"category_id":1,"id_":4}]}"#
        );
        let untracked = FramePredictions::new(6, &[TrackedPose { track_id: 0, ..poses[0].clone() }]);
        assert!(!serde_json::to_string(&untracked).unwrap().contains("id_"));
        assert_eq!(untracked.frame, 7);
    }
}
