//! Poses on images with a [`Predictor`]: the library's `pifpaf predict`.
//!
//! ```sh
//! cargo run --release -p pifpaf-nn --example predict -- CHECKPOINT IMAGE...
//! ```
//!
//! Prints one JSON line per image, `{"image": PATH, "predictions": [...]}` with openpifpaf's
//! annotation JSON in the image's pixels, as `pifpaf predict` without `--json-output`.

use pifpaf_nn::{DeviceName, Predictor, PredictorConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let checkpoint = args.next().ok_or("usage: predict CHECKPOINT IMAGE...")?;
    let images: Vec<std::path::PathBuf> = args.map(Into::into).collect();
    let config = PredictorConfig { checkpoint, device: DeviceName::Cpu, ..PredictorConfig::default() };
    let predictor = Predictor::new(&config)?;
    for (index, prediction) in predictor.predict_paths(images.clone(), false) {
        let poses: Vec<_> = prediction?.poses.iter().map(|pose| pose.to_json()).collect();
        println!("{}", serde_json::json!({"image": images[index], "predictions": poses}));
    }
    Ok(())
}
