//! Poses out of the decoder: keypoints, the instance score, openpifpaf's JSON and the COCO
//! results format (what `--write-predictions` writes and the evaluations read).

use serde::{Deserialize, Serialize};

/// One pose in the COCO results format (the list `pycocotools.COCO.loadRes` reads and
/// openpifpaf's `--write-predictions` writes). Other keys in a results file are ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoKeypointResult {
    /// The ground-truth image the pose was detected in.
    pub image_id: u64,
    /// The ground-truth category (1, `person`, for COCO).
    pub category_id: u64,
    /// `[x, y, v]` per keypoint, flat, in original image pixels. pycocotools ignores `v`.
    pub keypoints: Vec<f32>,
    /// The pose's score, which ranks the detections.
    pub score: f32,
    /// `[x, y, w, h]`. When present its `w * h` is the pose's area (pycocotools' `loadRes`
    /// takes a file with boxes as box results); when absent the area is that of the extent
    /// of every keypoint, confidence-0 ones included (`loadRes`'s keypoint branch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox: Option<[f32; 4]>,
}

/// One keypoint of a pose, in input pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Keypoint {
    /// Horizontal position.
    pub x: f32,
    /// Vertical position.
    pub y: f32,
    /// Confidence; `0` marks a keypoint that was not found.
    pub confidence: f32,
    /// Joint scale (openpifpaf `joint_scales`): the keypoint's spatial extent in pixels.
    pub scale: f32,
}

/// A pose: one keypoint per keypoint type and the instance score.
#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    /// Keypoints in field order.
    pub keypoints: Vec<Keypoint>,
    /// The weighted instance score ([`InstanceScore`]).
    pub score: f32,
    /// The COCO category, 1 for person.
    pub category_id: u32,
}

/// The instance score of paper Sec. IV-A "Instance Score and NMS": the keypoint confidences
/// sorted from highest to lowest, weighted by the normalized score weights (openpifpaf
/// `Annotation.score`; for COCO the three highest weigh 3x).
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceScore {
    weights: Vec<f64>,
}

impl InstanceScore {
    /// Weights as given in the head meta; they are normalized to sum to one.
    pub fn new(score_weights: &[f32]) -> Self {
        let sum: f64 = score_weights.iter().map(|&w| f64::from(w)).sum();
        Self { weights: score_weights.iter().map(|&w| f64::from(w) / sum).collect() }
    }

    /// The score of `keypoints`.
    pub fn score(&self, keypoints: &[Keypoint]) -> f32 {
        let mut confidences: Vec<f32> = keypoints.iter().map(|k| k.confidence).collect();
        confidences.sort_by(|a, b| b.total_cmp(a));
        confidences.iter().zip(&self.weights).map(|(&c, &w)| f64::from(c) * w).sum::<f64>() as f32
    }
}

/// One pose in openpifpaf's `.predictions.json` format (`Annotation.json_data`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnnotationJson {
    /// `[x, y, c] * n_keypoints`.
    pub keypoints: Vec<f64>,
    /// `[x, y, w, h]` around the visible keypoints and their joint scales.
    pub bbox: [f64; 4],
    /// Instance score.
    pub score: f64,
    /// COCO category.
    pub category_id: u32,
}

/// The bounding box `[x, y, w, h]` of the `keypoints` with a confidence, each grown by its
/// joint scale, in single precision (openpifpaf `Annotation.bbox_from_keypoints`); zeros when
/// none has a confidence.
pub fn keypoint_box(keypoints: &[Keypoint]) -> [f32; 4] {
    let visible = || keypoints.iter().filter(|k| k.confidence > 0.0);
    if visible().next().is_none() {
        return [0.0; 4];
    }
    let x = visible().map(|k| k.x - k.scale).fold(f32::INFINITY, f32::min);
    let y = visible().map(|k| k.y - k.scale).fold(f32::INFINITY, f32::min);
    let x2 = visible().map(|k| k.x + k.scale).fold(f32::NEG_INFINITY, f32::max);
    let y2 = visible().map(|k| k.y + k.scale).fold(f32::NEG_INFINITY, f32::max);
    [x, y, x2 - x, y2 - y]
}

impl Annotation {
    /// The bounding box `[x, y, w, h]` of the visible keypoints grown by their joint scales
    /// (openpifpaf `Annotation.bbox_from_keypoints`); zeros when none is visible.
    pub fn bbox(&self) -> [f32; 4] {
        keypoint_box(&self.keypoints)
    }

    /// openpifpaf's JSON (`json_data()`): coordinates rounded to two digits, visible
    /// confidences at least 0.01 (so that rounding keeps them visible), the score rounded to
    /// three digits and at least 0.001.
    pub fn to_json(&self) -> AnnotationJson {
        self.json_data(2)
    }

    /// openpifpaf's `json_data(coordinate_digits)`: [`Annotation::to_json`] with keypoints
    /// (confidences included) and box rounded to `coordinate_digits` digits, as
    /// openpifpafwebdemo writes its normalized poses with 5.
    pub fn json_data(&self, coordinate_digits: i32) -> AnnotationJson {
        let around = |v: f32| crate::numpy::around(f64::from(v), coordinate_digits);
        let keypoints = self
            .keypoints
            .iter()
            .flat_map(|k| {
                let c = if k.confidence > 0.0 { k.confidence.max(0.01) } else { k.confidence };
                [k.x, k.y, c].map(around)
            })
            .collect();
        AnnotationJson {
            keypoints,
            bbox: self.bbox().map(around),
            score: crate::numpy::around(f64::from(self.score), 3).max(0.001),
            category_id: self.category_id,
        }
    }

    /// This pose with `x` scaled by `sx`, `y` by `sy` and the joint scales by their mean
    /// (openpifpaf `Annotation.rescale((sx, sy))`, in single precision as its arrays).
    pub fn rescaled(&self, [sx, sy]: [f64; 2]) -> Annotation {
        let scale = (0.5 * (sx + sy)) as f32;
        let keypoints = self
            .keypoints
            .iter()
            .map(|k| Keypoint { x: k.x * sx as f32, y: k.y * sy as f32, scale: k.scale * scale, ..*k })
            .collect();
        Annotation { keypoints, ..self.clone() }
    }

    /// This pose in the COCO results format, rounded as in [`Annotation::to_json`].
    pub fn to_coco_result(&self, image_id: u64) -> CocoKeypointResult {
        let json = self.to_json();
        CocoKeypointResult {
            image_id,
            category_id: u64::from(json.category_id),
            keypoints: json.keypoints.iter().map(|&v| v as f32).collect(),
            score: json.score as f32,
            bbox: Some(json.bbox.map(|v| v as f32)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keypoint(x: f32, y: f32, confidence: f32, scale: f32) -> Keypoint {
        Keypoint { x, y, confidence, scale }
    }

    #[test]
    fn score_weighs_the_highest_confidences() {
        let score = InstanceScore::new(&[3.0, 1.0]);
        let kps = [keypoint(0.0, 0.0, 0.2, 1.0), keypoint(0.0, 0.0, 0.6, 1.0)];
        assert!((score.score(&kps) - (0.75 * 0.6 + 0.25 * 0.2)).abs() < 1e-7);
    }

    #[test]
    fn json_keeps_visible_keypoints_visible() {
        let ann = Annotation {
            keypoints: vec![keypoint(1.234, 5.675, 0.004, 2.0), keypoint(9.0, 9.0, 0.0, 1.0)],
            score: 0.0001,
            category_id: 1,
        };
        let json = ann.to_json();
        assert_eq!(json.keypoints, vec![1.23, 5.68, 0.01, 9.0, 9.0, 0.0]);
        assert_eq!(json.score, 0.001);
        assert_eq!(json.bbox, [-0.77, 3.68, 4.0, 4.0]);
        let text = serde_json::to_string(&json).unwrap();
        assert!(text.starts_with(r#"{"keypoints":[1.23,5.68,0.01,"#), "{text}");
        let result = serde_json::to_string(&ann.to_coco_result(7)).unwrap();
        assert!(result.starts_with(r#"{"image_id":7,"category_id":1,"keypoints":[1.23,5.68,0.01,"#), "{result}");
    }

    #[test]
    fn rescaled_json_data_is_openpifpafwebdemos() {
        let ann = Annotation {
            keypoints: vec![keypoint(320.0, 211.0, 0.8, 10.0), keypoint(0.0, 0.0, 0.0, 0.0)],
            score: 0.5,
            category_id: 1,
        };
        // openpifpaf: ann.rescale((1 / 640, 1 / 422)).json_data(coordinate_digits=5)
        let json = ann.rescaled([1.0 / 640.0, 1.0 / 422.0]).json_data(5);
        assert_eq!(json.keypoints, vec![0.5, 0.5, 0.8, 0.0, 0.0, 0.0]);
        let scale = 10.0 * 0.5 * (1.0 / 640.0 + 1.0 / 422.0);
        assert!((json.bbox[2] - 2.0 * scale).abs() < 1e-5, "{:?}", json.bbox);
        assert_eq!(ann.json_data(2), ann.to_json());
    }
}
