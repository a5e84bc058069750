//! A COCO keypoint annotation file (`person_keypoints_*.json`): its images and the ground truth
//! of one category, as openpifpaf's `CocoDataset` reads them (`NormalizeAnnotations`: keypoints
//! as `[x, y, v]` triples, missing keypoints of a crowd as zeros).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::encoder::GroundTruth;
use crate::metadata::wholebody;
use crate::{Error, Result};

/// One image entry.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct ImageEntry {
    /// Image id.
    pub id: u64,
    /// File name inside the image directory.
    pub file_name: String,
    /// Width in pixels.
    #[serde(default)]
    pub width: u32,
    /// Height in pixels.
    #[serde(default)]
    pub height: u32,
}

#[derive(Debug, Deserialize)]
struct RawAnnotation {
    #[serde(default)]
    id: u64,
    image_id: u64,
    #[serde(default)]
    category_id: u64,
    #[serde(default)]
    keypoints: Vec<f32>,
    /// COCO-WholeBody's other parts ([`wholebody::PARTS`]), joined after `keypoints`.
    #[serde(default)]
    foot_kpts: Vec<f32>,
    #[serde(default)]
    face_kpts: Vec<f32>,
    #[serde(default)]
    lefthand_kpts: Vec<f32>,
    #[serde(default)]
    righthand_kpts: Vec<f32>,
    bbox: [f32; 4],
    #[serde(default)]
    iscrowd: u8,
}

#[derive(Debug, Deserialize)]
struct RawFile {
    images: Vec<ImageEntry>,
    annotations: Vec<RawAnnotation>,
}

/// The images and the annotations of one category of a COCO keypoint file.
#[derive(Debug)]
pub struct CocoKeypoints {
    path: PathBuf,
    images: Vec<ImageEntry>,
    by_image: HashMap<u64, Vec<GroundTruth>>,
}

impl CocoKeypoints {
    /// Reads `path`, keeping the annotations of `category_id` (1, person, for COCO keypoints),
    /// each with `n_keypoints` keypoints. With 133, COCO-WholeBody's parts are joined
    /// ([`wholebody::PARTS`]) where an annotation has only the body under `keypoints`.
    pub fn open(path: &Path, category_id: u64, n_keypoints: usize) -> Result<Self> {
        let text = crate::limits::read_to_string(path, crate::limits::MAX_JSON_BYTES)?;
        let raw: RawFile = serde_json::from_str(&text).map_err(|error| Error::Json { path: path.to_owned(), error })?;
        let mut by_image: HashMap<u64, Vec<GroundTruth>> = HashMap::new();
        for mut a in raw.annotations.into_iter().filter(|a| a.category_id == category_id) {
            if a.keypoints.len() == 3 * wholebody::PARTS[0].1 && n_keypoints == wholebody::N_KEYPOINTS {
                for part in [&a.foot_kpts, &a.face_kpts, &a.lefthand_kpts, &a.righthand_kpts] {
                    a.keypoints.extend_from_slice(part);
                }
            }
            let keypoints = match a.keypoints.len() {
                0 => vec![[0.0; 3]; n_keypoints],
                n if n == 3 * n_keypoints => a.keypoints.chunks_exact(3).map(|k| [k[0], k[1], k[2]]).collect(),
                n => {
                    return Err(Error::invalid(
                        format!("{}: annotation {}", path.display(), a.id),
                        format!("{n} keypoint values, not 3 x {n_keypoints}"),
                    ));
                }
            };
            if a.bbox.iter().any(|v| !v.is_finite()) || a.bbox[2] < 0.0 || a.bbox[3] < 0.0 {
                return Err(Error::invalid(format!("{}: annotation {}", path.display(), a.id), "bad bbox"));
            }
            by_image.entry(a.image_id).or_default().push(GroundTruth {
                keypoints,
                bbox: a.bbox,
                iscrowd: a.iscrowd != 0,
            });
        }
        Ok(Self { path: path.to_owned(), images: raw.images, by_image })
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The images, in file order.
    pub fn images(&self) -> &[ImageEntry] {
        &self.images
    }

    /// The image `id`.
    pub fn image(&self, id: u64) -> Option<&ImageEntry> {
        self.images.iter().find(|i| i.id == id)
    }

    /// The images, in file order, with a person that is not a crowd and at least
    /// `min_kp_anns` such people with a labelled keypoint (openpifpaf `CocoDataset`'s
    /// `annotation_filter` with `min_kp_anns`).
    pub fn images_with_people(&self, min_kp_anns: usize) -> Vec<&ImageEntry> {
        let keep = |id: u64| {
            let people: Vec<_> = self.ground_truth(id).iter().filter(|a| !a.iscrowd).collect();
            let labelled = people.iter().filter(|a| a.keypoints.iter().any(|k| k[2] > 0.0)).count();
            !people.is_empty() && labelled >= min_kp_anns
        };
        self.images.iter().filter(|image| keep(image.id)).collect()
    }

    /// The annotations of image `id`, in file order (none for an image without any).
    pub fn ground_truth(&self, id: u64) -> &[GroundTruth] {
        self.by_image.get(&id).map_or(&[], Vec::as_slice)
    }
}
