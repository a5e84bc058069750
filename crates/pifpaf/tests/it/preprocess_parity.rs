//! The predictor preprocessing against openpifpaf's: the sample image preprocessed by
//! `network_fixture.py` (`input.npy`, via `openpifpaf.Predictor`'s transforms).

use std::path::Path;

use ndarray::ArrayD;
use ndarray_npy::read_npy;
use pifpaf::preprocess::{Preprocess, read_image};

#[test]
fn sample_image_matches_openpifpaf_input() {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    let image = read_image(&shared.join("data/samples/000000081988.jpg")).unwrap();
    let prepared = Preprocess::predictor(None, 1).unwrap().apply(&image).unwrap();
    let expected: ArrayD<f32> = read_npy(shared.join("reference/fixtures/network/shufflenetv2k16/input.npy")).unwrap();
    assert_eq!(expected.shape(), [1, 3, prepared.height, prepared.width]);
    let diffs: Vec<f32> = prepared.values.iter().zip(&expected).map(|(a, b)| (a - b).abs()).collect();
    let max = diffs.iter().fold(0.0f32, |m, &d| m.max(d));
    let off = diffs.iter().filter(|&&d| d > 1e-5).count();
    println!("max |diff| {max:.3e}, {off} of {} values above 1e-5", diffs.len());
    assert!(max <= 1e-5, "max |diff| {max}");
}

/// `--long-edge 321` against Pillow's bilinear rescale (`reference/preprocess_fixture.py`):
/// every pixel equal, and the inverse transform's scale as openpifpaf's meta.
#[test]
fn rescaled_images_match_pillow() {
    use pifpaf::preprocess::{MEAN, STD};
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/coco-mini");
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/preprocess");
    let preprocess = Preprocess::predictor(Some(321), 1).unwrap();
    for (image, dir) in
        [("000000000790.jpg", "train2017"), ("000000000139.jpg", "val2017"), ("000000000802.jpg", "val2017")]
    {
        let expected: ndarray::Array3<u8> = read_npy(fixtures.join(format!("{image}-321.npy"))).unwrap();
        let original = read_image(&shared.join(dir).join(image)).unwrap();
        let prepared = preprocess.apply(&original).unwrap();
        let (h, w) = (expected.shape()[0], expected.shape()[1]);
        let [left, top] = prepared.transform.offset.map(|o| (-o) as usize);
        let mut off = 0;
        for c in 0..3 {
            for y in 0..h {
                for x in 0..w {
                    let want = (f32::from(expected[[y, x, c]]) / 255.0 - MEAN[c]) / STD[c];
                    let got = prepared.values[(c * prepared.height + y + top) * prepared.width + x + left];
                    off += usize::from(got != want);
                }
            }
        }
        let (ow, oh) = original.dimensions();
        let scale = [(w - 1) as f32 / (ow - 1) as f32, (h - 1) as f32 / (oh - 1) as f32];
        println!("{image}: {off} of {} values differ", 3 * h * w);
        assert_eq!(off, 0, "{image}");
        assert_eq!(prepared.transform.scale, scale);
    }
}
