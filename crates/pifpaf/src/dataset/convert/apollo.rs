//! ApolloCar3D's keypoint text files into COCO keypoint files, as openpifpaf's
//! `plugins/apollocar3d/apollo_to_coco.py` writes `apollo_keypoints_{24,66}_{train,val}.json`.
//!
//! The raw training set (`3d-car-understanding-train/train/`) holds `images/<name>.jpg`,
//! `keypoints/<name>/<name>_<car>.txt` (one file per car: tab-separated rows of keypoint
//! number 0..65, x, y), `ignore_mask/<name>.jpg` (the regions not annotated, written as crowd
//! annotations) and the split lists `split/train-list.txt`, `split/validation-list.txt`.

use std::path::{Path, PathBuf};

use super::{AnnotationRecord, Category, CocoFile, ImageRecord, Info, require_dir};
use crate::metadata::Dataset;
use crate::{Error, Result};

/// `KPS_MAPPING`: the 66-keypoint numbers of the 24 keypoints, in their order.
const KPS_MAPPING: [usize; 24] =
    [49, 8, 57, 0, 52, 5, 11, 7, 20, 23, 24, 33, 25, 32, 28, 29, 46, 34, 37, 50, 65, 64, 9, 48];

/// The number of keypoints of the full car.
const N_66: usize = 66;

/// `apollo_keypoints_<n>_[sample_]<phase>.json`, the names `save_json_files` writes.
pub fn output_name(n_keypoints: usize, phase: &str, sample: bool) -> String {
    format!("apollo_keypoints_{n_keypoints}_{}{phase}.json", if sample { "sample_" } else { "" })
}

/// One image of a split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// The image file, `images/<name>`.
    pub image: PathBuf,
    /// The file name without extension.
    pub name: String,
    /// `im_id`: the number after the name's first `_` (`171206_034636094_Camera_5` ->
    /// 34636094).
    pub id: u64,
}

/// The raw dataset directory (`--dir_data` of the script).
#[derive(Debug, Clone)]
pub struct Apollo {
    root: PathBuf,
}

impl Apollo {
    /// Checks that `root` and its `ignore_mask/` directory exist, as the script's `__init__`.
    pub fn open(root: &Path) -> Result<Self> {
        require_dir(root, "ApolloCar3D directory")?;
        require_dir(&root.join("ignore_mask"), "crowd annotations (ignore_mask/)")?;
        Ok(Apollo { root: root.to_owned() })
    }

    /// The `train` and `val` entries of `split/train-list.txt` and `split/validation-list.txt`,
    /// in list order; an empty list is an error.
    pub fn split_entries(&self) -> Result<[(&'static str, Vec<Entry>); 2]> {
        let entries = |list: &str| -> Result<Vec<Entry>> {
            let list = self.root.join("split").join(list);
            let names = super::read_list(&list)?;
            if names.is_empty() {
                return Err(Error::dataset(&list, "the split list is empty"));
            }
            names
                .iter()
                .map(|file_name| {
                    let image = self.root.join("images").join(file_name);
                    let name =
                        Path::new(file_name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                    let id =
                        name.split('_').nth(1).and_then(|n| n.trim().parse().ok()).ok_or_else(|| {
                            Error::dataset(&list, format!("{file_name}: no number after the first `_`"))
                        })?;
                    Ok(Entry { image, name, id })
                })
                .collect()
        };
        Ok([("train", entries("train-list.txt")?), ("val", entries("validation-list.txt")?)])
    }

    /// The image record and the annotations (24- and 66-keypoint) of one image: one per car
    /// file `keypoints/<name>/<name>*.txt` (sorted; openpifpaf takes `glob`'s order), then one
    /// crowd annotation per region of `ignore_mask/<name>.jpg`.
    pub fn convert(&self, entry: &Entry) -> Result<(ImageRecord, [Vec<AnnotationRecord>; 2])> {
        let file_name = entry.image.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let size = super::image_size(&entry.image)?;
        let image = ImageRecord::new(file_name, entry.id, size);
        let (mut annotations_24, mut annotations_66) = (Vec::new(), Vec::new());
        for path in self.car_files(&entry.name)? {
            let [car_24, car_66] = car_annotations(&path, entry.id, size)?;
            annotations_24.push(car_24);
            annotations_66.push(car_66);
        }
        let mask = self.root.join("ignore_mask").join(format!("{}.jpg", entry.name));
        for crowd in super::crowd::crowd_annotations(&mask, entry.id)? {
            annotations_24.push(crowd.clone());
            annotations_66.push(crowd);
        }
        Ok((image, [annotations_24, annotations_66]))
    }

    fn car_files(&self, name: &str) -> Result<Vec<PathBuf>> {
        let dir = self.root.join("keypoints").join(name);
        let Ok(listing) = std::fs::read_dir(&dir) else { return Ok(Vec::new()) };
        let mut paths = Vec::new();
        for item in listing {
            let file = item.map_err(|e| Error::io(&dir, e))?.file_name();
            if file.to_str().is_some_and(|f| f.starts_with(name) && f.ends_with(".txt")) {
                paths.push(dir.join(file));
            }
        }
        paths.sort();
        Ok(paths)
    }
}

/// `np.loadtxt(path, delimiter='\t', ndmin=2)` of a car file: rows of keypoint number, x, y
/// (further columns ignored; `#` starts a comment, blank lines are skipped).
fn read_car(path: &Path) -> Result<Vec<(usize, f64, f64)>> {
    let text = crate::limits::read_to_string(path, crate::limits::MAX_XML_BYTES)?;
    let mut rows = Vec::new();
    let mut columns = None;
    for (line_index, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let fail = |reason: String| Error::dataset(path, format!("line {}: {reason}", line_index + 1));
        let values = line
            .split('\t')
            .map(|v| v.trim().parse::<f64>().map_err(|_| fail(format!("`{v}` is not a number"))))
            .collect::<Result<Vec<_>>>()?;
        if values.len() < 3 {
            return Err(fail(format!("{} columns, expected keypoint number, x and y", values.len())));
        }
        if *columns.get_or_insert(values.len()) != values.len() {
            return Err(fail(format!("{} columns after rows of {}", values.len(), columns.unwrap_or(0))));
        }
        // `int(kp[0])` truncates; the 66-keypoint array has no room outside 0..66
        let number = values[0].trunc();
        if !(0.0..N_66 as f64).contains(&number) {
            return Err(fail(format!("keypoint number {} is outside 0..{N_66}", values[0])));
        }
        rows.push((number as usize, values[1], values[2]));
    }
    if rows.is_empty() {
        return Err(Error::dataset(path, "no keypoints"));
    }
    Ok(rows)
}

/// `_process_annotation`: one car file as its 24- and its 66-keypoint annotation.
///
/// The box is the keypoints' tight box (all rows, also those the 24 keypoints leave out),
/// enlarged by 10% of its width and height on each side and clipped to the image:
/// `x0 = max(x_min - 0.1 w, 0)`, `x1 = min(x_min + 1.1 w, width)` (likewise in y), written as
/// `[int(x0), int(y0), int(x1 - x0), int(y1 - y0)]` (truncation); `area` is its `w * h`. The id
/// is the image id followed by the number after the file name's last `_`. Keypoints are
/// `[x, y, 2]`; a number given twice keeps its last row and counts twice in `num_keypoints`.
fn car_annotations(path: &Path, image_id: u64, (width, height): (u32, u32)) -> Result<[AnnotationRecord; 2]> {
    let rows = read_car(path)?;
    let min = |f: fn(&(usize, f64, f64)) -> f64| rows.iter().map(f).fold(f64::INFINITY, f64::min);
    let max = |f: fn(&(usize, f64, f64)) -> f64| rows.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let (x_min, y_min) = (min(|r| r.1), min(|r| r.2));
    let (w, h) = (max(|r| r.1) - x_min, max(|r| r.2) - y_min);
    let x0 = (x_min - 0.1 * w).max(0.0);
    let y0 = (y_min - 0.1 * h).max(0.0);
    let x1 = (x_min + 1.1 * w).min(f64::from(width));
    let y1 = (y_min + 1.1 * h).min(f64::from(height));
    let bbox = [x0 as i64, y0 as i64, (x1 - x0) as i64, (y1 - y0) as i64];

    let file_name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = file_name.rsplit('_').next().unwrap_or_default();
    let stem = Path::new(stem).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let car: u64 = stem
        .trim()
        .parse()
        .map_err(|_| Error::dataset(path, format!("`{stem}` after the file name's last `_` is not a car number")))?;
    let id = format!("{image_id}{car}")
        .parse()
        .map_err(|_| Error::dataset(path, format!("the annotation id {image_id}{car} is too large")))?;

    let record = |n_keypoints: usize, index: &dyn Fn(usize) -> Option<usize>| {
        let mut keypoints = vec![0.0; 3 * n_keypoints];
        let mut num_keypoints = 0;
        for &(number, x, y) in &rows {
            if let Some(i) = index(number) {
                keypoints[3 * i..3 * i + 3].copy_from_slice(&[x, y, 2.0]);
                num_keypoints += 1;
            }
        }
        AnnotationRecord {
            image_id,
            category_id: 1,
            iscrowd: 0,
            id,
            area: bbox[2] * bbox[3],
            bbox,
            num_keypoints,
            keypoints,
            segmentation: Vec::new(),
        }
    };
    let to_24 = |number: usize| KPS_MAPPING.iter().position(|&n| n == number);
    Ok([record(KPS_MAPPING.len(), &to_24), record(N_66, &Some)])
}

/// `initiate_json` for the 24- or 66-keypoint car: one `car` category with the 1-based skeleton
/// and the keypoint names. The description is openpifpaf's string as it writes it: its
/// `{n_kp}` is not formatted (the string is not an f-string).
pub fn coco_file(n_keypoints: usize, images: Vec<ImageRecord>, annotations: Vec<AnnotationRecord>) -> CocoFile {
    let pose = match n_keypoints {
        24 => Dataset::APOLLOCAR_24.pose(),
        _ => Dataset::APOLLOCAR_66.pose(),
    };
    CocoFile {
        info: Info::now("Conversion of ApolloCar3D dataset into MS-COCO format with {n_kp} keypoints"),
        categories: vec![Category {
            name: "car".into(),
            id: 1,
            skeleton: pose.skeleton_one_based(),
            supercategory: "car".into(),
            keypoints: pose.keypoints.iter().map(|k| k.to_string()).collect(),
        }],
        images,
        annotations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_grows_by_a_tenth_each_side_and_the_id_appends_the_car() {
        let dir = tempfile::Builder::new().prefix("pifpaf-apollo-").tempdir().unwrap();
        let path = dir.path().join("1_5_07.txt");
        std::fs::write(&path, "49\t10\t20\n0\t30.0\t40\n# a comment\n\n3.9\t95\t20\n").unwrap();
        let [car_24, car_66] = car_annotations(&path, 5, (100, 50)).unwrap();
        // x 10..95 (w 85), y 20..40 (h 20): x0 = 10 - 8.5, x1 = 10 + 93.5 clipped to 100
        assert_eq!((car_24.bbox, car_24.area, car_24.id), ([1, 18, 98, 24], 98 * 24, 57));
        assert_eq!(car_66.bbox, car_24.bbox);
        assert_eq!((car_24.num_keypoints, car_66.num_keypoints), (2, 3), "3 is not among the 24");
        assert_eq!(
            (&car_24.keypoints[..3], &car_24.keypoints[9..12]),
            (&[10.0, 20.0, 2.0][..], &[30.0, 40.0, 2.0][..])
        );
        assert_eq!(&car_66.keypoints[9..12], [95.0, 20.0, 2.0], "3.9 truncates to 3");
    }
}
