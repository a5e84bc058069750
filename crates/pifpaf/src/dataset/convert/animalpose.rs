//! Animal-Pose's VOC-style originals into COCO keypoint files, as openpifpaf's
//! `plugins/animalpose/scripts/voc_to_coco.py` writes `animal_keypoints_20_{train,val}.json`.
//!
//! The raw download (see openpifpaf's `plugins/animalpose/README.md`) holds two parts:
//! VOC2011 images (`TrainVal/VOCdevkit/VOC2011/JPEGImages/`) annotated in
//! `PASCAL2011_animal_annotation/<category>/`, and new images
//! (`animalpose_image_part2/<category>/`) annotated in `animalpose_anno2/<category>/`; one XML
//! file per animal. Which images are train and which val is openpifpaf's own pair of lists,
//! `plugins/animalpose/scripts/{train,val}.txt`.

use std::path::{Path, PathBuf};

use super::{AnnotationRecord, Category, CocoFile, ImageRecord, Info, read_list, require_dir};
use crate::metadata::Dataset;
use crate::{Error, Result};

/// `_CATEGORIES`: the annotation sub-directories, in the order they are searched.
const CATEGORIES: [&str; 5] = ["cat", "cow", "dog", "sheep", "horse"];

/// `ALTERNATIVE_NAMES`: the raw files' spelling of `ANIMAL_KEYPOINTS`, in the same order; both
/// spellings are accepted (`dataset_mappings`).
const ALTERNATIVE_NAMES: [&str; 20] = [
    "Nose",
    "L_Eye",
    "R_Eye",
    "L_EarBase",
    "R_EarBase",
    "Throat",
    "TailBase",
    "Withers",
    "L_F_Elbow",
    "R_F_Elbow",
    "L_B_Elbow",
    "R_B_Elbow",
    "L_F_Knee",
    "R_F_Knee",
    "L_B_Knee",
    "R_B_Knee",
    "L_F_Paw",
    "R_F_Paw",
    "L_B_Paw",
    "R_B_Paw",
];

/// One image of a split: its file, its id and the XML files of its animals.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// The image file.
    pub image: PathBuf,
    /// `im_id` of `_split_train_val`.
    pub id: u64,
    /// The animals' annotation files (sorted; openpifpaf takes `glob`'s directory order).
    pub annotations: Vec<PathBuf>,
}

/// `animal_keypoints_20_[sample_]<phase>.json`, the file name `process` saves a split under.
pub fn output_name(phase: &str, sample: bool) -> String {
    format!("animal_keypoints_20_{}{phase}.json", if sample { "sample_" } else { "" })
}

/// `_split_train_val`: the `train` and `val` entries of the lists, in list order. Fails (as the
/// script's asserts) when a raw directory is missing, when an image is in both lists or has no
/// annotation file, or when a name is neither `YYYY_NNNNNN.*` nor `<ca|co|do|sh|ho><digits>.*`.
pub fn split_entries(root: &Path, train_list: &Path, val_list: &Path) -> Result<[(&'static str, Vec<Entry>); 2]> {
    let images_1 = root.join("TrainVal/VOCdevkit/VOC2011/JPEGImages");
    let images_2 = root.join("animalpose_image_part2");
    let annotations_1 = root.join("PASCAL2011_animal_annotation");
    let annotations_2 = root.join("animalpose_anno2");
    for dir in [&images_1, &images_2, &annotations_1, &annotations_2] {
        require_dir(dir, "Animal-Pose directory")?;
    }
    let (train, val) = (read_list(train_list)?, read_list(val_list)?);
    if let Some(name) = train.iter().find(|name| val.contains(name)) {
        return Err(Error::dataset(val_list, format!("{name} is in the train list too")));
    }
    let entries = |names: &[String], list: &Path| -> Result<Vec<Entry>> {
        names
            .iter()
            .map(|name| {
                let fail = |reason: String| Error::dataset(list, format!("{name}: {reason}"));
                let stem = Path::new(name).file_stem().and_then(|s| s.to_str()).unwrap_or(name);
                let (id, image, annotation_dir) = match name.starts_with("20") {
                    // Pascal images: 2007_000175 -> "2007" + "175"
                    true => {
                        let (date, number) = stem.split_once('_').ok_or_else(|| fail("no `_` in the name".into()))?;
                        let id = format!("{}{}", python_int(date).map_err(&fail)?, python_int(number).map_err(&fail)?);
                        (id, images_1.join(name), &annotations_1)
                    }
                    // new images: ca12 -> "999" + "1" (cat) + "12"
                    false => {
                        let prefix = stem.get(..2).unwrap_or(stem);
                        let (index, category) = CATEGORIES
                            .iter()
                            .enumerate()
                            .find(|(_, c)| c.contains(prefix))
                            .ok_or_else(|| fail(format!("`{prefix}` names none of {CATEGORIES:?}")))?;
                        (
                            format!("999{}{}", index + 1, &stem[prefix.len()..]),
                            images_2.join(category).join(name),
                            &annotations_2,
                        )
                    }
                };
                let id = id.parse().map_err(|_| fail(format!("the image id `{id}` is not a number")))?;
                let annotations = find_annotations(annotation_dir, stem)?;
                if annotations.is_empty() {
                    return Err(fail(format!("no annotation file in {}/<category>/", annotation_dir.display())));
                }
                Ok(Entry { image, id, annotations })
            })
            .collect()
    };
    Ok([("train", entries(&train, train_list)?), ("val", entries(&val, val_list)?)])
}

/// Python's `int(text)` of a decimal string: leading zeros dropped.
fn python_int(text: &str) -> std::result::Result<u64, String> {
    text.trim().parse().map_err(|_| format!("`{text}` is not a number"))
}

/// `find_annotations`: in each category directory, the files `<stem>[_,.]*xml` (so `cow13`
/// does not pick up `cow130`'s files).
fn find_annotations(dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    for category in CATEGORIES {
        let dir = dir.join(category);
        let Ok(listing) = std::fs::read_dir(&dir) else { continue };
        let mut paths = Vec::new();
        for item in listing {
            let name = item.map_err(|e| Error::io(&dir, e))?.file_name();
            let Some(name) = name.to_str() else { continue };
            let matches = name
                .strip_prefix(stem)
                .is_some_and(|rest| rest.starts_with(['_', ',', '.']) && rest.len() >= 4 && rest.ends_with("xml"));
            if matches {
                paths.push(dir.join(name));
            }
        }
        paths.sort();
        found.extend(paths);
    }
    Ok(found)
}

/// `_process_image`: the image record, with the size read from the file.
pub fn image_record(entry: &Entry) -> Result<ImageRecord> {
    let file_name = entry.image.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(ImageRecord::new(file_name, entry.id, super::image_size(&entry.image)?))
}

/// `_process_annotation`: one animal's XML file as an annotation of image `image_id`.
///
/// `bbox` is `visible_bounds`' `xmin - 1`, `ymin - 1`, `width`, `height`, each rounded half to
/// even (Python's `round`) before the `- 1`; where `ymin` is missing the file's `xmax` stands
/// in for it, as in openpifpaf. A keypoint counts where its name is one of the 20 (either
/// spelling) and its `visible` attribute is exactly `1`: `x`, `y`, `v = 2`; a name given twice
/// keeps the last position and counts twice in `num_keypoints`. The annotation id is the
/// image id.
pub fn annotation(path: &Path, image_id: u64) -> Result<AnnotationRecord> {
    let fail = |reason: String| Error::dataset(path, reason);
    let text = crate::limits::read_to_string(path, crate::limits::MAX_XML_BYTES)?;
    let options = roxmltree::ParsingOptions { allow_dtd: true, ..Default::default() };
    let doc =
        roxmltree::Document::parse_with_options(&text, options).map_err(|e| fail(format!("malformed XML: {e}")))?;
    let root = doc.root_element();
    let only_child = |tag: &str| {
        let mut children = root.children().filter(|n| n.has_tag_name(tag));
        match (children.next(), children.next()) {
            (Some(node), None) => Ok(node),
            (None, _) => Err(fail(format!("no <{tag}> element"))),
            (Some(_), Some(_)) => Err(fail(format!("several <{tag}> elements (one animal per file is supported)"))),
        }
    };
    let number = |node: roxmltree::Node, name: &str| -> Result<f64> {
        let tag = node.tag_name().name();
        let value = node.attribute(name).ok_or_else(|| fail(format!("<{tag}> has no `{name}` attribute")))?;
        value
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| fail(format!("<{tag}> {name}=\"{value}\" is not a finite number")))
    };
    let bounds = only_child("visible_bounds")?;
    let rounded = |name: &str| number(bounds, name).map(|v| v.round_ties_even() as i64);
    let y_name = if bounds.attribute("ymin").is_some() { "ymin" } else { "xmax" };
    let bbox = [rounded("xmin")? - 1, rounded(y_name)? - 1, rounded("width")?, rounded("height")?];

    let pose = Dataset::ANIMALPOSE.pose();
    let mut keypoints = vec![0.0; 3 * pose.n_keypoints()];
    let mut num_keypoints = 0;
    for keypoint in only_child("keypoints")?.children().filter(|n| n.has_tag_name("keypoint")) {
        let name = keypoint.attribute("name").ok_or_else(|| fail("<keypoint> has no `name` attribute".into()))?;
        let index = pose.keypoint_index(name).or_else(|| ALTERNATIVE_NAMES.iter().position(|n| *n == name));
        let Some(index) = index else { continue };
        let visible =
            keypoint.attribute("visible").ok_or_else(|| fail(format!("keypoint {name} has no `visible` attribute")))?;
        if visible == "1" {
            keypoints[3 * index] = number(keypoint, "x")?;
            keypoints[3 * index + 1] = number(keypoint, "y")?;
            keypoints[3 * index + 2] = 2.0;
            num_keypoints += 1;
        }
    }
    Ok(AnnotationRecord {
        image_id,
        category_id: 1,
        iscrowd: 0,
        id: image_id,
        area: bbox[2] * bbox[3],
        bbox,
        num_keypoints,
        keypoints,
        segmentation: Vec::new(),
    })
}

/// `initiate_json` with the records of a split: one `animal` category with the 1-based
/// `ANIMAL_SKELETON` and, as openpifpaf writes it, no keypoint names.
pub fn coco_file(images: Vec<ImageRecord>, annotations: Vec<AnnotationRecord>) -> CocoFile {
    CocoFile {
        info: Info::now("Animalpose dataset with MS-COCO format"),
        categories: vec![Category {
            name: "animal".into(),
            id: 1,
            skeleton: Dataset::ANIMALPOSE.pose().skeleton_one_based(),
            supercategory: "animal".into(),
            keypoints: Vec::new(),
        }],
        images,
        annotations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_round_half_to_even_and_keypoints_need_visible_exactly_one() {
        let dir = tempfile::Builder::new().prefix("pifpaf-animalpose-").tempdir().unwrap();
        let path = dir.path().join("a.xml");
        let xml = r#"<annotation><visible_bounds xmin="2.5" ymin="3.5" width="4.5" height="7.5"/>
            <keypoints>
              <keypoint name="L_Eye" visible="1" x="1" y="2"/>
              <keypoint name="Nose" visible="1 " x="5" y="6"/>
              <keypoint name="Paw"/>
              <keypoint name="Tail" visible="1" x="3" y="4"/>
              <keypoint name="TailBase" visible="1" x="7.5" y="8"/>
            </keypoints></annotation>"#;
        std::fs::write(&path, xml).unwrap();
        let record = annotation(&path, 42).unwrap();
        assert_eq!((record.bbox, record.area, record.id), ([1, 3, 4, 8], 32, 42));
        assert_eq!(record.num_keypoints, 3, "Tail twice counts twice");
        assert_eq!(&record.keypoints[3..6], [1.0, 2.0, 2.0]);
        assert_eq!(&record.keypoints[..3], [0.0; 3]);
        assert_eq!(&record.keypoints[18..21], [7.5, 8.0, 2.0]);
    }

    #[test]
    fn glob_takes_the_stem_then_a_separator() {
        let tmp = tempfile::Builder::new().prefix("pifpaf-animalpose-glob-").tempdir().unwrap();
        let dir = tmp.path();
        for name in ["cow/co13.xml", "cow/co130.xml", "cow/co13_2.xml", "dog/co13,x.xml", "cow/co13.txt"] {
            std::fs::create_dir_all(dir.join(name).parent().unwrap()).unwrap();
            std::fs::write(dir.join(name), "").unwrap();
        }
        let found = find_annotations(dir, "co13").unwrap();
        let names: Vec<_> = found.iter().map(|p| p.strip_prefix(dir).unwrap().to_str().unwrap()).collect();
        assert_eq!(names, ["cow/co13.xml", "cow/co13_2.xml", "dog/co13,x.xml"]);
    }
}
