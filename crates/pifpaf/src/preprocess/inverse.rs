//! The inverse of the preprocessing, which maps poses from the network input's pixels back to
//! the original image's.

use serde::{Deserialize, Serialize};

use crate::annotation::{Annotation, Keypoint};

/// The inverse of a preprocessing's rescale and padding, from the `offset` and `scale` that
/// openpifpaf records in an image's meta: `x_original = (x_input + offset_x) / scale_x`
/// (openpifpaf `Annotation.inverse_transform` without rotation and flip).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InverseTransform {
    /// Added to input coordinates (negative of the padding on the left and top).
    pub offset: [f32; 2],
    /// Rescale factor of the preprocessing, per axis.
    pub scale: [f32; 2],
}

impl Default for InverseTransform {
    fn default() -> Self {
        Self { offset: [0.0; 2], scale: [1.0; 2] }
    }
}

impl InverseTransform {
    /// `annotation` in original image pixels; joint scales are divided by the horizontal scale.
    pub fn apply(&self, annotation: &Annotation) -> Annotation {
        let keypoints = annotation
            .keypoints
            .iter()
            .map(|k| Keypoint {
                x: (k.x + self.offset[0]) / self.scale[0],
                y: (k.y + self.offset[1]) / self.scale[1],
                scale: k.scale / self.scale[0],
                ..*k
            })
            .collect();
        Annotation { keypoints, ..annotation.clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_transform_removes_padding_then_scale() {
        let keypoint = |x, y, scale| Keypoint { x, y, confidence: 1.0, scale };
        let ann = Annotation { keypoints: vec![keypoint(10.0, 20.0, 4.0)], score: 1.0, category_id: 1 };
        let back = InverseTransform { offset: [-2.0, 4.0], scale: [0.5, 0.25] }.apply(&ann);
        assert_eq!(back.keypoints[0], keypoint(16.0, 96.0, 8.0));
    }
}
