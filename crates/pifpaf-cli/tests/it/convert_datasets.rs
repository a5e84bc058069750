//! `pifpaf convert-animalpose` and `pifpaf convert-apollo` on the raw trees of
//! `reference/convert_fixture.py`: the files openpifpaf's conversion scripts wrote from the same
//! input, field by field; the files load with pifpaf's COCO keypoint reader; bad input is a
//! one-line error naming the file.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common::{pifpaf, temp_dir};
use pifpaf::dataset::coco::CocoKeypoints;
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/convert")
}

fn path_str(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn assert_ok(output: &Output) {
    assert!(output.status.success(), "stderr: {}", String::from_utf8_lossy(&output.stderr));
}

/// Exit status 1 and one line on stderr mentioning every needle.
fn assert_fails(output: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    for needle in needles {
        assert!(stderr.contains(needle), "`{needle}` in: {stderr}");
    }
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for item in std::fs::read_dir(from).unwrap() {
        let item = item.unwrap();
        let target = to.join(item.file_name());
        match item.file_type().unwrap().is_dir() {
            true => copy_tree(&item.path(), &target),
            false => drop(std::fs::copy(item.path(), &target).unwrap()),
        }
    }
}

/// The written file equals the reference's, but for the conversion time, which has
/// `strftime`'s form.
fn assert_same_json(written: &Path, expected: &Path) {
    let mut got: Value = serde_json::from_str(&std::fs::read_to_string(written).unwrap()).unwrap();
    let want: Value = serde_json::from_str(&std::fs::read_to_string(expected).unwrap()).unwrap();
    let date = got["info"].as_object_mut().unwrap().remove("date_created").unwrap();
    let date = date.as_str().unwrap();
    assert!(date.ends_with(" +0000") && date.len() == 31 && &date[3..5] == ", ", "{date}");
    for key in ["info", "categories", "images"] {
        assert_eq!(got[key], want[key], "{key} of {}", written.display());
    }
    let (got, want) = (got["annotations"].as_array().unwrap(), want["annotations"].as_array().unwrap());
    assert_eq!(got.len(), want.len(), "{}", written.display());
    for (i, (got, want)) in got.iter().zip(want).enumerate() {
        assert_eq!(got, want, "annotation {i} of {}", written.display());
    }
}

fn convert_animalpose(raw: &Path, lists: &Path, out: &Path) -> Output {
    let (train, val) = (lists.join("train.txt"), lists.join("val.txt"));
    pifpaf(&[
        "-q",
        "convert-animalpose",
        "--dir-data",
        path_str(raw),
        "--dir-out",
        path_str(out),
        "--train-list",
        path_str(&train),
        "--val-list",
        path_str(&val),
    ])
}

#[test]
fn animalpose_matches_voc_to_coco() {
    let out_dir = temp_dir("convert-animalpose");
    let out = out_dir.path();
    let source = fixtures().join("animalpose");
    assert_ok(&convert_animalpose(&source.join("raw"), &source, out));
    for phase in ["train", "val"] {
        let name = format!("animal_keypoints_20_{phase}.json");
        let written = out.join("annotations").join(&name);
        assert_same_json(&written, &source.join("expected").join(&name));
        // pifpaf train --dataset animal reads them, with the images copied beside them
        let file = CocoKeypoints::open(&written, 1, 20).unwrap();
        for image in file.images() {
            assert!(out.join("images").join(phase).join(&image.file_name).is_file(), "{}", image.file_name);
        }
    }
    let train = CocoKeypoints::open(&out.join("annotations/animal_keypoints_20_train.json"), 1, 20).unwrap();
    // 2007_000175: a cat and a dog; the cat's box is round(10.5) - 1, round(11.5) - 1, 20, 8
    let animals = train.ground_truth(2_007_175);
    assert_eq!(animals.len(), 2);
    assert_eq!(animals[0].bbox, [9.0, 11.0, 20.0, 8.0]);
    assert_eq!(animals[0].keypoints[1], [12.0, 13.5, 2.0]); // L_Eye as L_eye
    assert_eq!(animals[0].keypoints[0], [0.0, 0.0, 0.0]); // the nose is not visible
    assert_eq!(train.ground_truth(99_911).len(), 1, "ca1 -> 999 1 1, without ca10's file");
    // a second run would duplicate the images: refused
    assert_fails(&convert_animalpose(&source.join("raw"), &source, out), &["is not empty"]);
}

fn convert_apollo(raw: &Path, out: &Path) -> Output {
    pifpaf(&["-q", "convert-apollo", "--dir-data", path_str(raw), "--dir-out", path_str(out), "--split-images"])
}

#[test]
fn apollo_matches_apollo_to_coco() {
    let out_dir = temp_dir("convert-apollo");
    let out = out_dir.path();
    let source = fixtures().join("apollo");
    assert_ok(&convert_apollo(&source.join("raw"), out));
    for n in [24, 66] {
        for phase in ["train", "val"] {
            let name = format!("apollo_keypoints_{n}_{phase}.json");
            let written = out.join("annotations").join(&name);
            assert_same_json(&written, &source.join("expected").join(&name));
            let file = CocoKeypoints::open(&written, 1, n).unwrap();
            for image in file.images() {
                assert!(out.join("images").join(phase).join(&image.file_name).is_file(), "{}", image.file_name);
            }
        }
    }
    let val = CocoKeypoints::open(&out.join("annotations/apollo_keypoints_24_val.json"), 1, 24).unwrap();
    let annotations = val.ground_truth(25_407_830);
    // the car: x in 10..30, y in 10..25, enlarged by 2 and 1.5 each side
    assert_eq!(annotations[0].bbox, [8.0, 8.0, 24.0, 18.0]);
    assert_eq!(annotations[0].keypoints[22], [11.0, 12.0, 2.0]); // keypoint 9, its last row
    // the mask's two blocks, the lower one first, crowd regions of no keypoints
    assert_eq!(annotations.iter().filter(|a| a.iscrowd).count(), 2);
    assert!(annotations[1].iscrowd && annotations[1].keypoints.iter().all(|k| *k == [0.0; 3]));
}

#[test]
fn malformed_animalpose_input_is_a_clear_error() {
    let source = fixtures().join("animalpose");
    let case = |name: &str, edit: &dyn Fn(&Path)| {
        let tmp = temp_dir(&format!("convert-animalpose-{name}"));
        let dir = tmp.path();
        copy_tree(&source, dir);
        edit(dir);
        convert_animalpose(&dir.join("raw"), dir, &dir.join("out"))
    };
    let cat = "raw/PASCAL2011_animal_annotation/cat/2007_000175_1.xml";
    let output = case("xml", &|dir| std::fs::write(dir.join(cat), "<annotation><keypoints>").unwrap());
    assert_fails(&output, &["2007_000175_1.xml", "malformed XML"]);
    let output = case("bounds", &|dir| std::fs::write(dir.join(cat), "<a><keypoints/></a>").unwrap());
    assert_fails(&output, &["2007_000175_1.xml", "no <visible_bounds> element"]);
    let bad_x = r#"<a><visible_bounds xmin="1" ymin="1" width="2" height="2"/>
        <keypoints><keypoint name="Nose" visible="1" x="left" y="3"/></keypoints></a>"#;
    let output = case("number", &|dir| std::fs::write(dir.join(cat), bad_x).unwrap());
    assert_fails(&output, &["2007_000175_1.xml", "x=\"left\" is not a finite number"]);
    let output = case("missing", &|dir| std::fs::remove_dir_all(dir.join("raw/animalpose_anno2")).unwrap());
    assert_fails(&output, &["animalpose_anno2", "not found"]);
    let output =
        case("no-annotation", &|dir| std::fs::remove_file(dir.join("raw/animalpose_anno2/cat/ca1.xml")).unwrap());
    assert_fails(&output, &["train.txt", "ca1.jpeg", "no annotation file"]);
    let output = case("both", &|dir| std::fs::write(dir.join("val.txt"), "ca1.jpeg\n").unwrap());
    assert_fails(&output, &["val.txt", "ca1.jpeg is in the train list too"]);
    let output = case("name", &|dir| std::fs::write(dir.join("val.txt"), "zz1.jpeg\n").unwrap());
    assert_fails(&output, &["val.txt", "zz1.jpeg", "names none of"]);
}

#[test]
fn malformed_apollo_input_is_a_clear_error() {
    let source = fixtures().join("apollo/raw");
    let car = "keypoints/171206_034636094_Camera_5/171206_034636094_Camera_5_0.txt";
    let case = |name: &str, edit: &dyn Fn(&Path)| {
        let tmp = temp_dir(&format!("convert-apollo-{name}"));
        let dir = tmp.path();
        copy_tree(&source, &dir.join("raw"));
        edit(&dir.join("raw"));
        convert_apollo(&dir.join("raw"), &dir.join("out"))
    };
    let output = case("range", &|raw| std::fs::write(raw.join(car), "70\t1.0\t2.0\n").unwrap());
    assert_fails(&output, &["Camera_5_0.txt", "line 1", "keypoint number 70 is outside 0..66"]);
    let output = case("number", &|raw| std::fs::write(raw.join(car), "1\t1.0\t2.0\n2\tx\t3\n").unwrap());
    assert_fails(&output, &["Camera_5_0.txt", "line 2", "`x` is not a number"]);
    let output = case("columns", &|raw| std::fs::write(raw.join(car), "1\t1.0\n").unwrap());
    assert_fails(&output, &["Camera_5_0.txt", "2 columns"]);
    let output = case("empty", &|raw| std::fs::write(raw.join(car), "\n").unwrap());
    assert_fails(&output, &["Camera_5_0.txt", "no keypoints"]);
    let output =
        case("mask", &|raw| std::fs::remove_file(raw.join("ignore_mask/171206_034636094_Camera_5.jpg")).unwrap());
    assert_fails(&output, &["ignore_mask/171206_034636094_Camera_5.jpg"]);
    let output = case("masks", &|raw| std::fs::remove_dir_all(raw.join("ignore_mask")).unwrap());
    assert_fails(&output, &["ignore_mask", "not found"]);
    let output = case("list", &|raw| std::fs::write(raw.join("split/validation-list.txt"), "\n").unwrap());
    assert_fails(&output, &["validation-list.txt", "empty"]);
    let output = case("id", &|raw| std::fs::write(raw.join("split/train-list.txt"), "image.jpg\n").unwrap());
    assert_fails(&output, &["train-list.txt", "image.jpg", "no number after the first `_`"]);
    let image = "images/171206_034636094_Camera_5.jpg";
    let output = case("image", &|raw| std::fs::write(raw.join(image), "not an image").unwrap());
    assert_fails(&output, &["171206_034636094_Camera_5.jpg", "cannot decode"]);
}
