//! The image pipeline of `predict` and `eval`: three overlapping stages — a thread reads,
//! decodes and preprocesses images; the calling thread runs the network on batches; a thread
//! hands each image's fields, in order, to the command's sink (decoding and writing).

use std::path::PathBuf;
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use ndarray::Array4;
use pifpaf::annotation::InverseTransform;
use pifpaf::image::RgbImage;
use pifpaf::preprocess::{Prepared, Preprocess, read_image};
use pifpaf_nn::Network;

/// One image's network output.
pub struct Computed {
    /// Its position in the image list.
    pub index: usize,
    /// From the fields' input pixels back to the image's.
    pub transform: InverseTransform,
    /// Every head's fields.
    pub fields: Vec<Array4<f32>>,
    /// The decoded image, when asked for.
    pub image: Option<RgbImage>,
}

struct Loaded {
    index: usize,
    prepared: Prepared,
    image: Option<RgbImage>,
}

/// How the images are run.
pub struct Images<'a> {
    /// The image files.
    pub paths: &'a [PathBuf],
    /// Their preprocessing.
    pub preprocess: &'a Preprocess,
    /// Images per network batch.
    pub batch_size: usize,
    /// Keep each decoded image for the sink.
    pub keep_images: bool,
    /// Advanced once per image, done or failed.
    pub progress: &'a ProgressBar,
}

/// Runs `network` over `images`, calling `sink` for each image's fields in order, on the
/// writer thread. An image that cannot be read, or a batch the network fails on, goes to
/// `failed` (with the image's index, the error naming the file) and the others go on; an error
/// of `sink` too. Returns the time spent in the network.
pub fn run(
    images: &Images<'_>,
    network: &Network,
    failed: impl Fn(usize, anyhow::Error) + Sync,
    mut sink: impl FnMut(Computed) -> Result<()> + Send,
) -> Result<Duration> {
    let (loaded_tx, loaded_rx) = sync_channel::<Loaded>(2 * images.batch_size);
    let (computed_tx, computed_rx) = sync_channel::<Computed>(2 * images.batch_size);
    let mut network_time = Duration::ZERO;
    std::thread::scope(|scope| -> Result<()> {
        scope.spawn(|| {
            for (index, path) in images.paths.iter().enumerate() {
                let loaded = read_image(path).and_then(|image| {
                    let prepared = images.preprocess.apply(&image)?;
                    Ok((prepared, images.keep_images.then_some(image)))
                });
                match loaded {
                    Ok((prepared, image)) => {
                        if loaded_tx.send(Loaded { index, prepared, image }).is_err() {
                            return;
                        }
                    }
                    Err(error) => {
                        failed(index, error.into());
                        images.progress.inc(1);
                    }
                }
            }
            drop(loaded_tx);
        });
        let writer = scope.spawn(|| {
            for computed in computed_rx {
                let index = computed.index;
                if let Err(error) = sink(computed) {
                    failed(index, error.context(images.paths[index].display().to_string()));
                }
                images.progress.inc(1);
            }
        });
        let mut batch: Vec<Loaded> = Vec::with_capacity(images.batch_size);
        // owned, so that the reader thread stops when this loop does
        let mut received = loaded_rx.into_iter();
        loop {
            batch.clear();
            batch.extend(received.by_ref().take(images.batch_size));
            if batch.is_empty() {
                break;
            }
            let prepared: Vec<&Prepared> = batch.iter().map(|l| &l.prepared).collect();
            let started = Instant::now();
            let result = network.fields(&prepared);
            network_time += started.elapsed();
            match result {
                Ok(per_image) => {
                    for (loaded, fields) in batch.iter_mut().zip(per_image) {
                        let (index, transform, image) = (loaded.index, loaded.prepared.transform, loaded.image.take());
                        computed_tx.send(Computed { index, transform, fields, image }).context("the writer stopped")?;
                    }
                }
                Err(error) => {
                    let error = anyhow::Error::from(error);
                    for loaded in &batch {
                        failed(loaded.index, anyhow::anyhow!("{}: {error:#}", images.paths[loaded.index].display()));
                        images.progress.inc(1);
                    }
                }
            }
        }
        drop(computed_tx);
        writer.join().map_err(|_| anyhow::anyhow!("the writer thread panicked"))?;
        Ok(())
    })?;
    Ok(network_time)
}
