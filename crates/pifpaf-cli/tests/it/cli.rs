//! The `pifpaf` binary end to end: outputs on the reference fixtures, and a one-line error with
//! a non-zero exit status, never a panic, for every bad input.

use crate::common::{pifpaf, shared, temp_dir};

use std::path::{Path, PathBuf};
use std::process::Output;

use ndarray::Array4;
use ndarray_npy::NpzWriter;

/// Asserts a clean failure: exit status 1 (2 for bad usage), one line on stderr that mentions
/// `needle`.
fn assert_fails(output: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(matches!(output.status.code(), Some(1 | 2)), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.contains(needle), "`{needle}` in: {stderr}");
}

fn write_npz(path: &Path, arrays: &[(&str, &Array4<f32>)]) {
    let mut npz = NpzWriter::new(std::fs::File::create(path).unwrap());
    for (name, array) in arrays {
        npz.add_array(*name, *array).unwrap();
    }
    npz.finish().unwrap();
}

fn fixture_image(case: &str, image: &str) -> PathBuf {
    shared().join("reference/fixtures/decoder").join(case).join(image)
}

#[test]
fn decode_writes_the_fixture_format() {
    let tmp = temp_dir("decode");
    let dir = tmp.path();
    let out = dir.join("poses.json");
    let fields = fixture_image("val-clean", "139").join("fields.npz");
    let output = pifpaf(&["decode", fields.to_str().unwrap(), "--json-output", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let ours: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture_image("val-clean", "139").join("decoded.json")).unwrap())
            .unwrap();
    let (ours, reference) = (ours.as_array().unwrap(), reference.as_array().unwrap());
    assert_eq!(ours.len(), reference.len());
    for (o, r) in ours.iter().zip(reference) {
        assert_eq!(o["keypoints"].as_array().unwrap().len(), 51);
        assert_eq!(o["joint_scales"].as_array().unwrap().len(), 17);
        assert!((o["score"].as_f64().unwrap() - r["score"].as_f64().unwrap()).abs() < 0.01);
    }
}

#[test]
fn decode_several_files_in_parallel_equals_one_by_one() {
    let files: Vec<PathBuf> =
        ["139", "34417", "109313"].iter().map(|i| fixture_image("val-noise03", i).join("fields.npz")).collect();
    let mut args = vec!["decode"];
    args.extend(files.iter().map(|f| f.to_str().unwrap()));
    let sequential = pifpaf(&args);
    args.extend(["--decoder-workers", "2"]);
    let parallel = pifpaf(&args);
    assert!(sequential.status.success() && parallel.status.success());
    assert_eq!(sequential.stdout, parallel.stdout);
    let all: serde_json::Value = serde_json::from_slice(&sequential.stdout).unwrap();
    assert_eq!(all.as_array().unwrap().len(), 3);
    let single = pifpaf(&["decode", files[1].to_str().unwrap()]);
    let single: serde_json::Value = serde_json::from_slice(&single.stdout).unwrap();
    assert_eq!(all[1]["annotations"], single);
}

#[test]
fn eval_coco_reproduces_pycocotools() {
    let case = shared().join("reference/fixtures/decoder/val-noise03");
    let gt = shared().join("data/coco-mini/annotations/person_keypoints_val2017.json");
    let output = pifpaf(&[
        "eval-coco",
        "--gt",
        gt.to_str().unwrap(),
        "--predictions",
        case.join("predictions.json").to_str().unwrap(),
        "--json",
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let ours: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case.join("summary.json")).unwrap()).unwrap();
    let (ours, reference) = (ours["stats"].as_array().unwrap(), summary["coco_stats"].as_array().unwrap());
    assert_eq!(ours.len(), 10);
    for (o, r) in ours.iter().zip(reference) {
        assert!((o.as_f64().unwrap() - r.as_f64().unwrap()).abs() < 1e-6);
    }
}

#[test]
fn bench_decoder_reports_a_median() {
    let case = shared().join("reference/fixtures/decoder/val-clean");
    let output = pifpaf(&["bench", "decoder", "--repeat", "1", "--json", case.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["images"], 39);
    assert!(report["median_ms"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_fields_files_are_one_line_errors() {
    let tmp = temp_dir("hostile");
    let dir = tmp.path();
    let good = std::fs::read(fixture_image("val-clean", "139").join("fields.npz")).unwrap();
    let truncated = dir.join("truncated.npz");
    std::fs::write(&truncated, &good[..good.len() / 3]).unwrap();
    let text = dir.join("text.npz");
    std::fs::write(&text, "not an archive").unwrap();
    let missing = dir.join("missing.npz");

    let cif = Array4::<f32>::zeros((17, 5, 6, 8));
    let caf = Array4::<f32>::zeros((19, 8, 6, 8));
    let wrong_shape = dir.join("wrong-shape.npz");
    write_npz(&wrong_shape, &[("cif", &Array4::<f32>::zeros((17, 4, 6, 8))), ("caf", &caf)]);
    let no_caf = dir.join("no-caf.npz");
    write_npz(&no_caf, &[("cif", &cif)]);
    let mut nan_cif = cif.clone();
    nan_cif[[3, 1, 2, 2]] = 0.9;
    nan_cif[[3, 2, 2, 2]] = f32::NAN;
    let nan = dir.join("nan.npz");
    write_npz(&nan, &[("cif", &nan_cif), ("caf", &caf)]);
    let mut inf_caf = caf.clone();
    inf_caf[[0, 1, 0, 0]] = f32::INFINITY;
    let inf = dir.join("inf.npz");
    write_npz(&inf, &[("cif", &cif), ("caf", &inf_caf)]);

    for (path, needle) in [
        (&truncated, "truncated.npz"),
        (&text, "not an .npz"),
        (&missing, "missing.npz"),
        (&wrong_shape, "expected shape (17, 5, H, W)"),
        (&no_caf, "`caf`"),
        (&nan, "NaN at [3, 2, 2, 2]"),
        (&inf, "inf at [0, 1, 0, 0]"),
    ] {
        assert_fails(&pifpaf(&["decode", path.to_str().unwrap()]), needle);
    }
}

#[test]
fn empty_and_zero_size_fields_decode_to_no_poses() {
    let tmp = temp_dir("empty");
    let dir = tmp.path();
    for (name, h, w) in [("zeros.npz", 6, 8), ("zero-size.npz", 0, 8), ("one-cell.npz", 1, 1)] {
        let path = dir.join(name);
        write_npz(&path, &[("cif", &Array4::zeros((17, 5, h, w))), ("caf", &Array4::zeros((19, 8, h, w)))]);
        let output = pifpaf(&["decode", path.to_str().unwrap()]);
        assert!(output.status.success(), "{name}: {}", String::from_utf8_lossy(&output.stderr));
        assert_eq!(String::from_utf8_lossy(&output.stdout).trim(), "[]", "{name}");
    }
}

#[test]
fn bad_arguments_and_evaluation_inputs_are_one_line_errors() {
    let tmp = temp_dir("eval");
    let dir = tmp.path();
    let gt = shared().join("data/coco-mini/annotations/person_keypoints_val2017.json");
    let malformed = dir.join("malformed.json");
    std::fs::write(&malformed, "[{\"image_id\": 139, ").unwrap();
    let fields = fixture_image("val-clean", "139").join("fields.npz");
    let fields = fields.to_str().unwrap();
    let predictions = shared().join("reference/fixtures/decoder/val-clean/predictions.json");
    assert_fails(
        &pifpaf(&["eval-coco", "--gt", "/nonexistent/gt.json", "--predictions", predictions.to_str().unwrap()]),
        "/nonexistent/gt.json",
    );
    assert_fails(
        &pifpaf(&["eval-coco", "--gt", gt.to_str().unwrap(), "--predictions", malformed.to_str().unwrap()]),
        "malformed.json",
    );
    assert_fails(&pifpaf(&["decode", fields, "--seed-threshold", "7"]), "seed threshold");
    assert_fails(&pifpaf(&["decode", fields, "--stride", "0"]), "stride");
    assert_fails(&pifpaf(&["decode", fields, "--dataset", "apollo-66"]), "expected shape (66, 5, H, W)");
    assert_fails(&pifpaf(&["decode", fields, "--json-output", "/nonexistent/dir/out.json"]), "/nonexistent/dir");
    assert_fails(&pifpaf(&["decode"]), "required");
    assert_fails(&pifpaf(&["decode", fields, "--connection-method", "best"]), "best");
    assert_fails(&pifpaf(&["decode", fields, "--dataset", "coco"]), "cocokp");
    assert_fails(&pifpaf(&["frobnicate"]), "frobnicate");
}

/// The library's errors name no flags; the binary names the flag behind them: a head
/// `--dense-connections` asks for and the checkpoint lacks, a batch without a long edge.
#[test]
fn library_errors_gain_the_flag_that_caused_them() {
    let detector = shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl");
    let detector = detector.to_str().unwrap();
    let image = crate::predict::detector_images().swap_remove(0);
    let predict = |flags: &[&str]| {
        let mut args = vec!["predict", "--checkpoint", detector, "--device", "cpu", &image];
        args.extend(flags);
        pifpaf(&args)
    };
    assert_fails(
        &predict(&["--dense-connections"]),
        "pifpaf: error: --dense-connections: checkpoint heads: no dense-connection CAF head caf25",
    );
    assert_fails(
        &predict(&["--batch-size", "2"]),
        "pifpaf: error: --long-edge, --batch-size: invalid batch size: above 1 needs a long edge",
    );
}

/// `pifpaf decode` with openpifpaf's decoder flags against openpifpaf decoding the same fields
/// with the same flags (`reference/fixtures/decoder-options`, made by
/// `reference/dense_fixture.py --no-dense --decoder-args=...`): every reference pose has one of
/// ours with the keypoints visible in both within 0.5 px and the score within 0.01.
#[test]
fn decoder_flags_match_openpifpaf() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/decoder-options");
    for case in ["greedy", "seeds-nms", "no-rescore", "thresholds"] {
        let dir = root.join(case);
        let mut images: Vec<PathBuf> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
        images.sort();
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(images[0].join("meta.json")).unwrap()).unwrap();
        let flags: Vec<String> =
            meta["decoder_args"].as_array().unwrap().iter().map(|f| f.as_str().unwrap().to_owned()).collect();
        assert!(!flags.is_empty(), "{case}");
        let fields: Vec<String> = images.iter().map(|i| i.join("fields.npz").to_string_lossy().into_owned()).collect();
        let mut args: Vec<&str> = vec!["decode"];
        args.extend(fields.iter().map(String::as_str));
        args.extend(flags.iter().map(String::as_str));
        let output = pifpaf(&args);
        assert!(output.status.success(), "{case}: {}", String::from_utf8_lossy(&output.stderr));
        let decoded: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        let (mut n_ref, mut n_ours) = (0, 0);
        for (image, result) in images.iter().zip(decoded.as_array().unwrap()) {
            let reference: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(image.join("decoded.json")).unwrap()).unwrap();
            let (reference, ours) = (reference.as_array().unwrap(), result["annotations"].as_array().unwrap());
            n_ref += reference.len();
            n_ours += ours.len();
            for r in reference {
                let close = |o: &serde_json::Value| {
                    let values = |p: &serde_json::Value, key: &str| -> Vec<f64> {
                        p[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
                    };
                    let (ok, rk) = (values(o, "keypoints"), values(r, "keypoints"));
                    (o["score"].as_f64().unwrap() - r["score"].as_f64().unwrap()).abs() <= 0.01
                        && ok.chunks(3).zip(rk.chunks(3)).all(|(a, b)| {
                            a[2] <= 0.0 || b[2] <= 0.0 || ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() <= 0.5
                        })
                };
                assert!(ours.iter().any(close), "{case}/{}: a reference pose is not matched", image.display());
            }
        }
        assert_eq!(n_ours, n_ref, "{case}: pose count");
    }
}

/// `decode --coco-results` then `eval-coco`: the reference's AP, from the command line alone.
#[test]
fn decoded_coco_results_score_as_the_reference() {
    let case = shared().join("reference/fixtures/decoder/val-noise03-complete");
    let mut fields: Vec<String> = std::fs::read_dir(&case)
        .unwrap()
        .map(|e| e.unwrap().path().join("fields.npz"))
        .filter(|p| p.exists())
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    fields.sort();
    let results_dir = temp_dir("coco-results");
    let results = results_dir.path().join("results.json");
    let mut args = vec!["decode", "--force-complete-pose", "--coco-results", results.to_str().unwrap()];
    args.extend(fields.iter().map(String::as_str));
    let output = pifpaf(&args);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let gt = shared().join("data/coco-mini/annotations/person_keypoints_val2017.json");
    let output =
        pifpaf(&["eval-coco", "--gt", gt.to_str().unwrap(), "--predictions", results.to_str().unwrap(), "--json"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let ours: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case.join("summary.json")).unwrap()).unwrap();
    let (ours, reference) = (ours["stats"][0].as_f64().unwrap(), summary["coco_stats"][0].as_f64().unwrap());
    assert!((ours - reference).abs() <= 0.005, "AP {ours} vs {reference}");
    // without a meta.json beside the fields there is nothing to un-pad with
    let lone_dir = temp_dir("coco-results-lone");
    let lone = lone_dir.path().join("fields.npz");
    std::fs::copy(&fields[0], &lone).unwrap();
    assert_fails(
        &pifpaf(&["decode", lone.to_str().unwrap(), "--coco-results", results.to_str().unwrap()]),
        "meta.json",
    );
}

#[test]
fn checkpoint_info_lists_tensors_and_metas() {
    let path = shared().join("reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl");
    let output = pifpaf(&["checkpoint-info", path.to_str().unwrap(), "--json"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let info: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(info["tensors"].as_array().unwrap().len(), 340);
    assert_eq!(info["head_metas"][0]["class"], "Cif");
    assert_eq!(info["head_metas"][1]["skeleton"].as_array().unwrap().len(), 19);
    let text_dir = temp_dir("checkpoint");
    let text = text_dir.path().join("text.pkl");
    std::fs::write(&text, "not a checkpoint").unwrap();
    assert_fails(&pifpaf(&["checkpoint-info", text.to_str().unwrap()]), "text.pkl");
}

/// `eval-posetrack`: poseval's AP beside its tracking metrics, in the table and the JSON.
#[test]
fn eval_posetrack_prints_ap_and_mota() {
    let fixture = shared().join("reference/fixtures/posetrack");
    let (gt, pred) = (fixture.join("gt"), fixture.join("pred"));
    let args = ["eval-posetrack", "--gt", gt.to_str().unwrap(), "--predictions", pred.to_str().unwrap()];
    let output = pifpaf(&args);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let text = String::from_utf8_lossy(&output.stdout);
    let ap_table = [
        "Average Precision (AP) metric:",
        r"& Head & Shou & Elb  & Wri  & Hip  & Knee & Ankl & Total\\",
        r"& 10.8 & 25.4 & 31.1 & 30.6 & 30.5 & 25.0 &  9.4 & 22.4 \\",
    ];
    assert!(text.contains(&ap_table.join("\n")), "{text}");
    assert!(text.contains("Multiple Object Tracking (MOT) metrics:"), "{text}");

    let output = pifpaf(&[&args[..], &["--json"]].concat());
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    for key in ["mota", "motp", "pre", "rec", "ap"] {
        assert_eq!(json[key].as_array().map(Vec::len), Some(16), "{key}");
    }
    assert!((json["ap"][15].as_f64().unwrap() - 22.43163579806569).abs() < 1e-9);

    let empty_dir = temp_dir("eval-posetrack-empty");
    let empty = empty_dir.path();
    assert_fails(
        &pifpaf(&["eval-posetrack", "--gt", empty.to_str().unwrap(), "--predictions", pred.to_str().unwrap()]),
        "no *.json files",
    );
}

/// `pifpaf decode-tracking` on both tracking fixture sequences: every frame's tracked poses as
/// openpifpaf's `TrackingPose` gives them (same ids in the same order, keypoints within 0.01 px,
/// confidences and scores within 1e-4), and one-line errors for folders without frames.
#[test]
fn decode_tracking_gives_the_reference_tracks() {
    let out_dir = temp_dir("decode-tracking");
    let out = out_dir.path().join("tracks.json");
    for sequence in ["seq-val217285", "seq-val350679-noise02"] {
        let dir = shared().join("reference/fixtures/tracking").join(sequence);
        let run = pifpaf(&["decode-tracking", dir.to_str().unwrap(), "--json-output", out.to_str().unwrap()]);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let ours: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("meta.json")).unwrap()).unwrap();
        let frames = ours.as_array().unwrap();
        assert_eq!(frames.len() as u64, meta["frames"].as_u64().unwrap(), "{sequence}");
        let mut n = 0;
        for (k, frame) in frames.iter().enumerate() {
            let path = dir.join(format!("frame{k}/tracked.json"));
            let reference: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
            let (ours, reference) = (frame.as_array().unwrap(), reference.as_array().unwrap());
            let ids = |poses: &[serde_json::Value]| poses.iter().map(|p| p["track_id"].as_u64()).collect::<Vec<_>>();
            assert_eq!(ids(ours), ids(reference), "{sequence} frame {k}: track ids");
            for (o, r) in ours.iter().zip(reference) {
                let floats = |v: &serde_json::Value| {
                    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>()
                };
                assert!((o["score"].as_f64().unwrap() - r["score"].as_f64().unwrap()).abs() <= 1e-4);
                for (i, (a, b)) in floats(&o["keypoints"]).iter().zip(floats(&r["keypoints"])).enumerate() {
                    let tolerance = if i % 3 == 2 { 1e-4 } else { 0.01 };
                    assert!((a - b).abs() <= tolerance, "{sequence} frame {k} track {}: {a} vs {b}", r["track_id"]);
                }
                n += 1;
            }
        }
        assert!(n > 0, "{sequence}: no tracked poses");
    }
    let empty_dir = temp_dir("decode-tracking-empty");
    let empty = empty_dir.path();
    assert_fails(&pifpaf(&["decode-tracking", empty.to_str().unwrap()]), "no frame0/, frame1/, ... folders inside");
    std::fs::create_dir_all(empty.join("frame1")).unwrap();
    assert_fails(&pifpaf(&["decode-tracking", empty.to_str().unwrap()]), "frame0/ is missing");
}
