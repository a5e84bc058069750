//! The video layer end to end with the `ffmpeg` program (`apt install ffmpeg`; `.ci/run`
//! installs it): videos made by ffmpeg itself read back frame by frame, image directories,
//! the errors a user meets, and the three writers.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use pifpaf::annotation::{Annotation, Keypoint};
use pifpaf::image::{Rgb, RgbImage};
use pifpaf::posetrack::{PoseTrack18, PoseTrackImage, PoseTrackWriter};
use pifpaf::tracking::TrackedPose;
use pifpaf::video::{Ffmpeg, FramePredictions, FrameSource, JsonLinesWriter, SourceKind, SourceOptions, VideoWriter};

/// A fresh temporary directory for one test, removed when the guard drops.
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("pifpaf-video-{name}-")).tempdir().unwrap()
}

/// Runs ffmpeg quietly with `args`, asserting success.
fn ffmpeg(args: &[&str]) {
    let output = Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-y"])
        .args(args)
        .output()
        .expect("the ffmpeg program is needed for these tests: apt install ffmpeg");
    assert!(output.status.success(), "ffmpeg {args:?}: {}", String::from_utf8_lossy(&output.stderr));
}

/// Colours far apart in every channel, so that lossy encoding keeps them apart.
const COLOURS: [[u8; 3]; 6] =
    [[220, 30, 30], [30, 200, 40], [40, 40, 210], [230, 220, 40], [30, 210, 220], [128, 128, 128]];

/// One solid 64x48 PNG per colour, `000.png`, `001.png`, ...
fn colour_frames(dir: &Path) {
    for (i, colour) in COLOURS.iter().enumerate() {
        RgbImage::from_pixel(64, 48, Rgb(*colour)).save(dir.join(format!("{i:03}.png"))).unwrap();
    }
}

/// The colour frames as an H.264 (or MPEG-4) video at 5 fps.
fn colour_video(dir: &Path) -> PathBuf {
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    colour_frames(&frames);
    let video = dir.join("colours.mp4");
    let pattern = frames.join("%03d.png");
    ffmpeg(&["-framerate", "5", "-i", pattern.to_str().unwrap(), "-pix_fmt", "yuv420p", video.to_str().unwrap()]);
    video
}

fn assert_close(got: [u8; 3], want: [u8; 3], what: &str) {
    let off = got.iter().zip(want).map(|(&g, w)| g.abs_diff(w)).max().unwrap();
    assert!(off <= 10, "{what}: {got:?} is not close to {want:?}");
}

fn read_all(source: &Path, options: &SourceOptions) -> Vec<pifpaf::video::Frame> {
    FrameSource::open(source, options).unwrap().collect::<Result<_, _>>().unwrap()
}

#[test]
fn a_testsrc_video_reads_back_frame_by_frame() {
    let tmp = temp_dir("testsrc");
    let dir = tmp.path();
    let video = dir.join("testsrc.mkv");
    ffmpeg(&["-f", "lavfi", "-i", "testsrc=size=64x48:rate=5", "-frames:v", "7", video.to_str().unwrap()]);
    let source = FrameSource::open(&video, &SourceOptions::default()).unwrap();
    let info = source.info().clone();
    assert_eq!((info.kind, info.size, info.fps), (SourceKind::Video, Some((64, 48)), 5.0));
    let frames: Vec<_> = source.collect::<Result<_, _>>().unwrap();
    assert_eq!(frames.len(), 7);
    for (i, frame) in frames.iter().enumerate() {
        assert_eq!((frame.index, frame.image.dimensions(), frame.path.as_deref()), (i as u64, (64, 48), None));
        assert!((frame.timestamp_s - i as f64 / 5.0).abs() < 1e-12);
    }
    // testsrc moves: consecutive frames differ.
    assert_ne!(frames[0].image, frames[1].image);
}

#[test]
fn video_frames_keep_their_colours_and_order() {
    let tmp = temp_dir("colours");
    let dir = tmp.path();
    let video = colour_video(dir);
    let frames = read_all(&video, &SourceOptions::default());
    assert_eq!(frames.len(), COLOURS.len());
    for (frame, colour) in frames.iter().zip(COLOURS) {
        assert_close(frame.image.get_pixel(32, 24).0, colour, &format!("frame {}", frame.index));
    }
}

#[test]
fn start_max_and_skip_frames_select_video_frames() {
    let tmp = temp_dir("select");
    let dir = tmp.path();
    let video = colour_video(dir);
    let options = SourceOptions { start_frame: 1, max_frames: Some(2), skip_frames: 1, ..SourceOptions::default() };
    let frames = read_all(&video, &options);
    assert_eq!(frames.iter().map(|f| f.index).collect::<Vec<_>>(), [1, 3]);
    assert_close(frames[1].image.get_pixel(10, 10).0, COLOURS[3], "frame 3");
    assert!((frames[1].timestamp_s - 0.6).abs() < 1e-12);
    let rest = read_all(&video, &SourceOptions { start_frame: 4, ..SourceOptions::default() });
    assert_eq!(rest.iter().map(|f| f.index).collect::<Vec<_>>(), [4, 5]);
}

#[test]
fn a_source_dropped_early_does_not_hang() {
    let tmp = temp_dir("drop");
    let dir = tmp.path();
    let video = dir.join("long.mkv");
    ffmpeg(&["-f", "lavfi", "-i", "testsrc=size=320x240:rate=25", "-frames:v", "500", video.to_str().unwrap()]);
    let mut source = FrameSource::open(&video, &SourceOptions::default()).unwrap();
    assert!(source.next().unwrap().is_ok());
    drop(source);
    let taken =
        FrameSource::open(&video, &SourceOptions { max_frames: Some(3), ..SourceOptions::default() }).unwrap().count();
    assert_eq!(taken, 3);
}

#[test]
fn an_image_directory_is_a_sequence_in_file_name_order() {
    let tmp = temp_dir("images");
    let dir = tmp.path();
    colour_frames(dir);
    // A JPEG among the PNGs, an upper-case extension, and files that are not images.
    let coco = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/coco-mini/val2017/000000000139.jpg");
    std::fs::copy(&coco, dir.join("002b.jpg")).unwrap();
    std::fs::rename(dir.join("004.png"), dir.join("004.PNG")).unwrap();
    std::fs::write(dir.join("notes.txt"), "not an image").unwrap();
    std::fs::create_dir(dir.join("000-subdir.png")).unwrap();
    let options = SourceOptions { fps: 10.0, ..SourceOptions::default() };
    let source = FrameSource::open(dir, &options).unwrap();
    assert_eq!((source.info().kind, source.info().frame_count, source.info().fps), (SourceKind::Images, Some(7), 10.0));
    let frames: Vec<_> = source.collect::<Result<_, _>>().unwrap();
    let names: Vec<_> =
        frames.iter().map(|f| f.path.as_ref().unwrap().file_name().unwrap().to_str().unwrap()).collect();
    assert_eq!(names, ["000.png", "001.png", "002.png", "002b.jpg", "003.png", "004.PNG", "005.png"]);
    assert_eq!(frames[0].image.get_pixel(0, 0).0, COLOURS[0]);
    assert_eq!(frames[3].image.dimensions(), (640, 426));
    assert_eq!(frames[5].image.get_pixel(0, 0).0, COLOURS[4]);
    assert!((frames[6].timestamp_s - 0.6).abs() < 1e-12);
    // Skipping passes over images without decoding them.
    let options = SourceOptions { start_frame: 2, skip_frames: 2, ..SourceOptions::default() };
    assert_eq!(read_all(dir, &options).iter().map(|f| f.index).collect::<Vec<_>>(), [2, 5]);
}

fn open_error(source: &Path, options: &SourceOptions) -> String {
    FrameSource::open(source, options).unwrap_err().to_string()
}

#[test]
fn sources_that_cannot_be_read_are_errors_naming_them() {
    let tmp = temp_dir("errors");
    let dir = tmp.path();
    let missing = dir.join("missing.mp4");
    let message = open_error(&missing, &SourceOptions::default());
    assert!(message.starts_with(&format!("{}: ", missing.display())) && message.contains("No such file"), "{message}");

    let text = dir.join("notes.mp4");
    std::fs::write(&text, "this is not a video\n").unwrap();
    let message = open_error(&text, &SourceOptions::default());
    assert!(message.starts_with(&format!("{}: ffprobe failed (exit status: 1): ", text.display())), "{message}");
    assert!(message.contains("Invalid data found when processing input"), "{message}");

    let audio = dir.join("tone.wav");
    ffmpeg(&["-f", "lavfi", "-i", "sine=duration=0.2", audio.to_str().unwrap()]);
    assert_eq!(open_error(&audio, &SourceOptions::default()), format!("{}: no video stream", audio.display()));

    let empty = dir.join("empty");
    std::fs::create_dir(&empty).unwrap();
    let message = open_error(&empty, &SourceOptions::default());
    assert!(message.ends_with("the directory holds no .jpg, .jpeg or .png image"), "{message}");

    let broken = dir.join("broken");
    std::fs::create_dir(&broken).unwrap();
    std::fs::write(broken.join("000.jpg"), [0xFF, 0xD8, 0xFF, 0xE0, 0x00]).unwrap();
    let error = FrameSource::open(&broken, &SourceOptions::default()).unwrap().next().unwrap().unwrap_err();
    assert!(matches!(error, pifpaf::Error::Image { .. }), "{error}");

    let video = dir.join("testsrc.mkv");
    ffmpeg(&["-f", "lavfi", "-i", "testsrc=size=32x32:rate=5", "-frames:v", "2", video.to_str().unwrap()]);
    let programs = Ffmpeg { ffmpeg: "pifpaf-no-such-ffmpeg".into(), ffprobe: "ffprobe".into() };
    let message = open_error(&video, &SourceOptions { programs, ..SourceOptions::default() });
    assert!(message.starts_with(&format!("{}: the `pifpaf-no-such-ffmpeg` program was not found", video.display())));
    assert!(message.contains("apt install ffmpeg"), "{message}");
}

#[test]
fn damaged_videos_fail_or_report_what_ffmpeg_skipped() {
    let tmp = temp_dir("damaged");
    let dir = tmp.path();
    let whole = dir.join("whole.mp4");
    let args = ["-f", "lavfi", "-i", "testsrc=size=320x240:rate=25", "-frames:v", "100", "-pix_fmt", "yuv420p"];
    // The index (moov) at the end, as ffmpeg writes it: a cut file has none and cannot be read.
    ffmpeg(&[&args[..], &[whole.to_str().unwrap()]].concat());
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let message = open_error(&cut, &SourceOptions::default());
    assert!(message.starts_with(&format!("{}: ffprobe failed (exit status: 1): ", cut.display())), "{message}");
    // The index first (`+faststart`): ffmpeg decodes what is left and says what it skipped.
    let faststart = dir.join("faststart.mp4");
    ffmpeg(&[&args[..], &["-movflags", "+faststart", faststart.to_str().unwrap()]].concat());
    let bytes = std::fs::read(&faststart).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let mut source = FrameSource::open(&cut, &SourceOptions::default()).unwrap();
    let frames = source.by_ref().collect::<Result<Vec<_>, _>>().unwrap();
    assert!(!frames.is_empty() && frames.len() <= 100, "{} frames", frames.len());
    assert!(source.ffmpeg_messages().is_some_and(|m| !m.is_empty()));
    // An intact video leaves no messages.
    let mut source = FrameSource::open(&whole, &SourceOptions::default()).unwrap();
    assert_eq!(source.by_ref().count(), 100);
    assert_eq!(source.ffmpeg_messages(), None);
}

#[test]
fn a_truncated_raw_stream_ends_in_an_error_naming_the_frame() {
    let bytes = vec![9u8; 2 * 4 * 4 * 3 + 10];
    let source =
        FrameSource::raw(std::io::Cursor::new(bytes), 4, 4, Path::new("cut.rgb"), &SourceOptions::default()).unwrap();
    let frames: Vec<_> = source.collect();
    assert_eq!(frames.len(), 3);
    assert!(frames[..2].iter().all(|f| f.as_ref().is_ok_and(|f| f.image.get_pixel(3, 3).0 == [9; 3])));
    let message = frames[2].as_ref().unwrap_err().to_string();
    assert_eq!(message, "cut.rgb: the stream ends inside frame 2 (10 of its 48 bytes): the last frame is truncated");
}

/// A 17-keypoint pose of `track_id` around `(x, y)`.
fn pose(track_id: u64, x: f32, y: f32) -> TrackedPose {
    let keypoints = (0..17)
        .map(|k| Keypoint { x: x + k as f32, y: y + 0.5 * k as f32, confidence: 0.05 * k as f32, scale: 1.0 })
        .collect();
    TrackedPose { track_id, annotation: Annotation { keypoints, score: 0.456, category_id: 1 } }
}

fn keys(value: &serde_json::Value) -> BTreeSet<&str> {
    value.as_object().unwrap().keys().map(String::as_str).collect()
}

#[test]
fn posetrack_files_round_trip_with_openpifpafs_fields() {
    let tmp = temp_dir("posetrack");
    let dir = tmp.path();
    let mut writer = PoseTrackWriter::default();
    for frame in 0..3u64 {
        let mut image = PoseTrackImage::new(format!("images/val/000342_mpii_test/{frame:06}.jpg"), 10003420000 + frame);
        image.vid_id = Some("000342".into());
        image.nframes = Some(3);
        image.extra.insert("has_no_densepose".into(), true.into());
        let poses: Vec<_> = (1..=frame).map(|t| pose(t, 10.0 * t as f32, 20.0)).collect();
        writer.add_frame(image, 30, 48, &poses);
    }
    let path = dir.join("000342_mpii_test.json");
    writer.write(&path).unwrap();

    let text = std::fs::read_to_string(&path).unwrap();
    let back: PoseTrack18 = serde_json::from_str(&text).unwrap();
    assert_eq!(&back, writer.document());
    assert_eq!((back.images.len(), back.annotations.len()), (3, 3));

    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(keys(&value), BTreeSet::from(["images", "annotations", "categories"]));
    let image = &value["images"][2];
    assert_eq!(keys(image), BTreeSet::from(["file_name", "id", "frame_id", "vid_id", "nframes", "has_no_densepose"]));
    let annotation = &value["annotations"][2];
    let fields = ["bbox", "keypoints", "track_id", "image_id", "image_file", "category_id", "scores", "score"];
    assert_eq!(keys(annotation), BTreeSet::from(fields));
    assert_eq!(annotation["image_id"], image["frame_id"]);
    assert_eq!(annotation["image_file"], image["file_name"]);
    assert_eq!((annotation["track_id"].as_u64(), annotation["score"].as_f64()), (Some(2), Some(0.46)));
    assert_eq!(annotation["keypoints"].as_array().unwrap().len(), 51);
    assert_eq!(annotation["scores"].as_array().unwrap().len(), 17);
    // Keypoint 0 has confidence 0 and keypoint 16 lies beyond x = 29, outside the image: zeroed.
    assert_eq!(back.annotations[2].keypoints[..6], [0.0, 0.0, 0.0, 21.0, 20.5, 0.05]);
    assert_eq!(back.annotations[2].keypoints[48..], [0.0; 3]);
    let category = &value["categories"][0];
    assert_eq!((category["name"].as_str(), category["id"].as_u64()), (Some("person"), Some(1)));
    assert_eq!(category["keypoints"].as_array().unwrap().len(), 17);
    assert!(!dir.join("000342_mpii_test.json.partial").exists());
}

#[test]
fn json_lines_have_one_line_per_frame() {
    let tmp = temp_dir("jsonl");
    let dir = tmp.path();
    let path = dir.join("clip.mp4.openpifpaf.json");
    let mut writer = JsonLinesWriter::create(&path).unwrap();
    for frame in 0..4u64 {
        let poses: Vec<_> = (0..frame % 3).map(|t| pose(t + 1, 5.0, 5.0)).collect();
        writer.write_frame(frame, &poses).unwrap();
    }
    assert_eq!(writer.lines(), 4);
    assert!(!path.exists(), "the file appears only when finished");
    writer.finish().unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<FramePredictions> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4);
    assert_eq!(lines.iter().map(|l| l.frame).collect::<Vec<_>>(), [1, 2, 3, 4]);
    assert_eq!(lines.iter().map(|l| l.predictions.len()).collect::<Vec<_>>(), [0, 1, 2, 0]);
    assert_eq!(lines[2].predictions[1].track_id, Some(2));
    assert!(text.starts_with("{\"frame\":1,\"predictions\":[]}\n{\"frame\":2,\"predictions\":[{\"keypoints\":["));

    let unfinished = dir.join("unfinished.json");
    let mut writer = JsonLinesWriter::create(&unfinished).unwrap();
    writer.write_frame(0, &[]).unwrap();
    drop(writer);
    assert!(!unfinished.exists());
    assert_eq!(std::fs::read_to_string(dir.join("unfinished.json.partial")).unwrap().lines().count(), 1);
}

#[test]
fn written_videos_read_back() {
    let tmp = temp_dir("writer");
    let dir = tmp.path();
    let path = dir.join("out.mp4");
    // Odd sides: padded to even ones for yuv420p.
    let mut writer = VideoWriter::create(&path, 33, 25, 5.0, &Ffmpeg::default()).unwrap();
    for colour in COLOURS {
        writer.write_frame(&RgbImage::from_pixel(33, 25, Rgb(colour))).unwrap();
    }
    let wrong = writer.write_frame(&RgbImage::new(10, 10)).unwrap_err().to_string();
    assert!(wrong.ends_with("frame 6 is 10x10, the video 33x25"), "{wrong}");
    assert!(dir.join("out.partial.mp4").exists() || !path.exists());
    writer.finish().unwrap();
    assert!(!dir.join("out.partial.mp4").exists());
    let frames = read_all(&path, &SourceOptions::default());
    assert_eq!(frames.len(), COLOURS.len());
    for (frame, colour) in frames.iter().zip(COLOURS) {
        assert_eq!(frame.image.dimensions(), (34, 26));
        assert_close(frame.image.get_pixel(16, 12).0, colour, &format!("written frame {}", frame.index));
    }
}

#[test]
fn video_writer_failures_carry_ffmpegs_message() {
    let tmp = temp_dir("writer-errors");
    let dir = tmp.path();
    let programs = Ffmpeg::default();
    let nowhere = dir.join("no-such-dir/out.mp4");
    let result = VideoWriter::create(&nowhere, 16, 16, 5.0, &programs)
        .and_then(|mut w| (0..50).try_for_each(|_| w.write_frame(&RgbImage::new(16, 16))).and_then(|()| w.finish()));
    let message = result.unwrap_err().to_string();
    assert!(message.starts_with(&format!("{}: ffmpeg failed (exit status: 1): ", nowhere.display())), "{message}");
    assert!(message.contains("No such file or directory"), "{message}");

    let unknown = dir.join("out.nosuchformat");
    let mut writer = VideoWriter::create(&unknown, 16, 16, 5.0, &programs).unwrap();
    let result = writer.write_frame(&RgbImage::new(16, 16)).and_then(|()| writer.finish());
    let message = result.unwrap_err().to_string();
    assert!(
        message.contains("ffmpeg failed") && message.contains("Unable to find a suitable output format"),
        "{message}"
    );

    let missing = Ffmpeg { ffmpeg: "pifpaf-no-such-ffmpeg".into(), ..Ffmpeg::default() };
    let message = VideoWriter::create(&dir.join("x.mp4"), 16, 16, 5.0, &missing).unwrap_err().to_string();
    assert!(message.contains("apt install ffmpeg"), "{message}");

    // A writer dropped unfinished leaves nothing behind.
    let dropped = dir.join("dropped.mp4");
    let mut writer = VideoWriter::create(&dropped, 16, 16, 5.0, &programs).unwrap();
    writer.write_frame(&RgbImage::new(16, 16)).unwrap();
    drop(writer);
    assert!(!dropped.exists() && !dir.join("dropped.partial.mp4").exists());
}
