//! Conversions of raw dataset downloads into the COCO keypoint files training reads:
//! Animal-Pose's VOC-style XML annotations ([`animalpose`], openpifpaf's
//! `plugins/animalpose/scripts/voc_to_coco.py`) and ApolloCar3D's per-car keypoint text files
//! ([`apollo`], openpifpaf's `plugins/apollocar3d/apollo_to_coco.py`).
//!
//! Both scripts write the same record layout, reproduced here field by field and in their key
//! order: `info`, `categories`, `images` (with `coco_url` and `date_captured` "unknown",
//! `license` 1) and `annotations` (`category_id` 1, an empty `segmentation`).

pub mod animalpose;
pub mod apollo;
mod crowd;

use std::path::Path;

use serde::Serialize;

use crate::{Error, Result};

/// A converted COCO keypoint file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CocoFile {
    /// Where it comes from and when it was written.
    pub info: Info,
    /// The one category.
    pub categories: Vec<Category>,
    /// The images, in split-list order.
    pub images: Vec<ImageRecord>,
    /// The annotations, image by image.
    pub annotations: Vec<AnnotationRecord>,
}

/// The `info` record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Info {
    /// `https://github.com/openpifpaf/openpifpaf`, as openpifpaf writes it.
    pub url: String,
    /// `"%a, %d %b %Y %H:%M:%S +0000"` of the conversion time (in UTC here; openpifpaf formats
    /// its local time with the same `+0000`).
    pub date_created: String,
    /// The dataset, in words.
    pub description: String,
}

impl Info {
    fn now(description: &str) -> Self {
        Info {
            url: "https://github.com/openpifpaf/openpifpaf".into(),
            date_created: date_created(std::time::SystemTime::now()),
            description: description.into(),
        }
    }
}

/// The `categories` record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Category {
    /// `animal` or `car`.
    pub name: String,
    /// Always 1.
    pub id: u64,
    /// The skeleton, 1-based.
    pub skeleton: Vec<[usize; 2]>,
    /// Same as `name`.
    pub supercategory: String,
    /// The keypoint names (empty for Animal-Pose, as openpifpaf writes it).
    pub keypoints: Vec<String>,
}

/// One `images` record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImageRecord {
    /// Always "unknown".
    pub coco_url: String,
    /// The image's file name (no directory).
    pub file_name: String,
    /// The image id, derived from the file name.
    pub id: u64,
    /// Always 1.
    pub license: u64,
    /// Always "unknown".
    pub date_captured: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl ImageRecord {
    fn new(file_name: String, id: u64, (width, height): (u32, u32)) -> Self {
        ImageRecord {
            coco_url: "unknown".into(),
            file_name,
            id,
            license: 1,
            date_captured: "unknown".into(),
            width,
            height,
        }
    }
}

/// One `annotations` record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnnotationRecord {
    /// The image's id.
    pub image_id: u64,
    /// Always 1.
    pub category_id: u64,
    /// 1 for a crowd region (ApolloCar3D's ignore masks), else 0.
    pub iscrowd: u8,
    /// The annotation id (not unique for Animal-Pose: openpifpaf gives each animal its image's
    /// id).
    pub id: u64,
    /// `bbox` width times height.
    pub area: i64,
    /// `[x, y, w, h]`, integers.
    pub bbox: [i64; 4],
    /// The number of labelled keypoints.
    pub num_keypoints: usize,
    /// `[x, y, v]` triples, `v` 2 where labelled and all zeros elsewhere; empty for a crowd.
    pub keypoints: Vec<f64>,
    /// Always empty.
    pub segmentation: Vec<()>,
}

/// Writes `file` as JSON to `path`.
pub fn write_json(path: &Path, file: &CocoFile) -> Result<()> {
    let text = serde_json::to_string(file).map_err(|error| Error::json(path, error))?;
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// The width and height of a JPEG or PNG file, from its header (PIL's `Image.open(...).size`).
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    let bytes = crate::limits::read(path, crate::limits::MAX_IMAGE_BYTES)?;
    let fail = |reason: String| Error::Image { path: path.to_owned(), reason };
    if crate::jpeg::is_jpeg(&bytes) {
        let (w, h) = crate::jpeg::size(&bytes).map_err(fail)?;
        let side = |s: usize| u32::try_from(s).map_err(|e| fail(e.to_string()));
        return Ok((side(w)?, side(h)?));
    }
    image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| fail(e.to_string()))?
        .into_dimensions()
        .map_err(|e| fail(e.to_string()))
}

/// Reads a split list, one file name a line (Python's `splitlines`: `\n`, `\r\n` or `\r`, as
/// openpifpaf's Animal-Pose lists are written); blank lines are skipped.
fn read_list(path: &Path) -> Result<Vec<String>> {
    let text = crate::limits::read_to_string(path, crate::limits::MAX_XML_BYTES)?;
    Ok(text.split(['\n', '\r']).map(str::trim).filter(|l| !l.is_empty()).map(String::from).collect())
}

/// Fails with a message naming `path` unless it is a directory (the scripts' `assert
/// os.path.isdir`).
fn require_dir(path: &Path, what: &str) -> Result<()> {
    match path.is_dir() {
        true => Ok(()),
        false => Err(Error::dataset(path, format!("{what} not found"))),
    }
}

/// `time.strftime("%a, %d %b %Y %H:%M:%S +0000")` of `time`, in UTC.
fn date_created(time: std::time::SystemTime) -> String {
    const DAYS: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MONTHS: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];
    let secs = time.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rest) = (secs / 86_400, secs % 86_400);
    // days since 1970-01-01 to a civil date (H. Hinnant's algorithm), days >= 0
    let z = days + 719_468;
    let era = z / 146_097;
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + u64::from(month <= 2);
    format!(
        "{}, {day:02} {} {year} {:02}:{:02}:{:02} +0000",
        DAYS[(days % 7) as usize],
        MONTHS[(month - 1) as usize],
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_formatted_as_strftime() {
        let at = |s| std::time::UNIX_EPOCH + std::time::Duration::from_secs(s);
        assert_eq!(date_created(at(0)), "Thu, 01 Jan 1970 00:00:00 +0000");
        // 2024-02-29 13:05:09 UTC, a Thursday
        assert_eq!(date_created(at(1_709_211_909)), "Thu, 29 Feb 2024 13:05:09 +0000");
    }

    #[test]
    fn lists_split_on_any_line_ending() {
        let dir = tempfile::Builder::new().prefix("pifpaf-list-").tempdir().unwrap();
        let path = dir.path().join("l.txt");
        std::fs::write(&path, "a.jpg\rb.jpg\r\nc.jpg\n\nd.jpg").unwrap();
        assert_eq!(read_list(&path).unwrap(), ["a.jpg", "b.jpg", "c.jpg", "d.jpg"]);
    }
}
