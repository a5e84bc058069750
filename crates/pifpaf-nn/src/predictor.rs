//! openpifpaf's `Predictor` (`openpifpaf/predictor.py`): a network, the preprocessing of its
//! input and the decoder bound to its heads — images in, poses in the images' own pixels out.
//!
//! One image at a time ([`Predictor::predict`]) or a stream of image files
//! ([`Predictor::predict_paths`]) through three overlapping stages, as openpifpaf's
//! `Predictor.images` with its data loader: a thread reads, decodes and preprocesses the images;
//! a thread runs the network on batches and leaves their fields on the device; the caller's
//! thread, iterating, copies each batch's fields to the host and decodes them while the network
//! runs the next batch.
//!
//! ```no_run
//! use pifpaf_nn::{Predictor, PredictorConfig};
//!
//! let predictor = Predictor::new(&PredictorConfig::default())?;
//! let image = pifpaf::preprocess::read_image("examples/000000081988.jpg".as_ref())?;
//! for pose in predictor.predict(&image)?.poses {
//!     println!("{:.3} {:?}", pose.score, pose.keypoints[0]);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::ops::Deref;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::SyncSender;
use std::time::{Duration, Instant};

use ndarray::Array4;
use pifpaf::annotation::Annotation;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::image::{ImageBuffer, Rgb, RgbImage};
use pifpaf::preprocess::{InverseTransform, Prepared, Preprocess, read_image};

use crate::inference::first_image;
use crate::pipeline::Pipeline;
use crate::{DeviceFields, DeviceName, Error, LoadOptions, Network, Result, zoo};

/// How [`Predictor::new`] builds a predictor: openpifpaf's `Predictor` arguments and class
/// attributes (`checkpoint`, `long_edge`, `batch_size`, the decoder's settings).
#[derive(Debug, Clone, PartialEq)]
pub struct PredictorConfig {
    /// A published checkpoint's name (fetched once into torch hub's cache), a URL, a local
    /// openpifpaf checkpoint (`.pkl`) or pifpaf's conversion of one (`.safetensors`).
    pub checkpoint: String,
    /// The device the network runs on.
    pub device: DeviceName,
    /// Rescale every image's long edge to this many pixels (openpifpaf `Predictor.long_edge`;
    /// `None`: as they are).
    pub long_edge: Option<u32>,
    /// Images per network batch; above 1 needs `long_edge` (images are padded to a square).
    pub batch_size: usize,
    /// The CIF/CAF decoder's settings.
    pub decoder: CifCafConfig,
    /// Also read the dense-connection CAF head `caf25` (openpifpaf `--dense-connections`).
    pub dense_connections: bool,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        Self {
            checkpoint: "shufflenetv2k16".into(),
            device: DeviceName::Auto,
            long_edge: None,
            batch_size: 1,
            decoder: CifCafConfig::default(),
            dense_connections: false,
        }
    }
}

/// The CIF/CAF decoder bound to the heads of a network it reads: the first CIF head, the CAF
/// head after it (as openpifpaf's `CifCaf.factory` pairs them) and, with dense connections, the
/// `caf25` head.
#[derive(Debug, Clone)]
pub struct PoseDecoder {
    decoder: CifCaf,
    /// The heads read, CIF first.
    heads: Vec<usize>,
}

impl PoseDecoder {
    pub(crate) fn new(decoder: CifCaf, heads: Vec<usize>) -> Self {
        Self { decoder, heads }
    }

    /// The poses in one image's fields (every head's, in head order), in the fields' input
    /// pixels, best first.
    pub fn decode(&self, fields: &[Array4<f32>]) -> Result<Vec<Annotation>> {
        let head = |i: usize| {
            fields.get(i).map(|f| f.view()).ok_or_else(|| Error::Input {
                what: "fields".into(),
                reason: format!("{} heads, the decoder reads head {i}", fields.len()),
            })
        };
        let cif = head(self.heads[0])?;
        let cafs = self.heads[1..].iter().map(|&i| head(i)).collect::<Result<Vec<_>>>()?;
        Ok(self.decoder.decode(cif, &cafs)?)
    }

    /// The decoder itself, for fields given head by head.
    pub fn decoder(&self) -> &CifCaf {
        &self.decoder
    }
}

/// One image's result.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// The poses in the image's own pixels, best first.
    pub poses: Vec<Annotation>,
    /// Every head's fields `(fields, components, h, w)` in openpifpaf's eval layout, positions in
    /// field cells of the network's input.
    pub fields: Vec<Array4<f32>>,
    /// From the network input's pixels back to the image's.
    pub transform: InverseTransform,
    /// The decoded image, where [`Predictor::predict_paths`] was asked to keep it.
    pub image: Option<RgbImage>,
    /// Where the image's time went.
    pub timing: Timing,
}

/// Where an image's time went.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timing {
    /// In the network: the image's share of its batch's time there (launching the batch and
    /// waiting for its fields), so that the images' times add up to the network's.
    pub network: Duration,
    /// In the decoder.
    pub decoder: Duration,
}

/// A network, its preprocessing and its decoder.
pub struct Predictor {
    inner: Arc<Inner>,
}

struct Inner {
    network: Network,
    preprocess: Preprocess,
    decoder: PoseDecoder,
    batch_size: usize,
}

impl Predictor {
    /// Loads the configured checkpoint (downloading a published one on first use) for
    /// inference on the configured device.
    pub fn new(config: &PredictorConfig) -> Result<Self> {
        Self::with_download_progress(config, &mut |_, _| {})
    }

    /// [`Predictor::new`], reporting a download's progress to `progress` (bytes done, total).
    pub fn with_download_progress(
        config: &PredictorConfig,
        progress: &mut dyn FnMut(u64, Option<u64>),
    ) -> Result<Self> {
        let device = config.device.device()?;
        let preprocess = Preprocess::predictor(config.long_edge, config.batch_size)?;
        let path = zoo::resolve(&config.checkpoint, progress)?;
        let network = Network::from_checkpoint(&path, &device, LoadOptions::default())?;
        let decoder = network.decoder(config.decoder.clone(), config.dense_connections)?;
        Self::from_parts(network, preprocess, decoder, config.batch_size)
    }

    /// A predictor of a loaded network with any preprocessing (openpifpaf's evaluation uses its
    /// own) and a decoder of the network's heads.
    pub fn from_parts(
        network: Network,
        preprocess: Preprocess,
        decoder: PoseDecoder,
        batch_size: usize,
    ) -> Result<Self> {
        if batch_size == 0 {
            return Err(Error::Input { what: "batch size".into(), reason: "0 images a batch".into() });
        }
        Ok(Self { inner: Arc::new(Inner { network, preprocess, decoder, batch_size }) })
    }

    /// The network.
    pub fn network(&self) -> &Network {
        &self.inner.network
    }

    /// The decoder.
    pub fn decoder(&self) -> &PoseDecoder {
        &self.inner.decoder
    }

    /// The poses of one image, whose pixels may lie in any buffer (an [`RgbImage`], or
    /// borrowed: a numpy array's, say).
    pub fn predict<C: Deref<Target = [u8]>>(&self, image: &ImageBuffer<Rgb<u8>, C>) -> Result<Prediction> {
        let prepared = self.inner.preprocess.apply(image)?;
        let started = Instant::now();
        let fields = first_image(self.inner.network.fields(&[&prepared])?)?;
        let network = started.elapsed();
        self.inner.finish(fields, prepared.transform, None, network)
    }

    /// The poses of each image file, in order, the three stages overlapped (see the module
    /// docs): `(index in paths, result)`. An image that cannot be read, or a batch the network
    /// fails on, is an `Err` for that image (naming the file) and the others go on. With
    /// `keep_images` each prediction holds its decoded image.
    pub fn predict_paths(&self, paths: Vec<PathBuf>, keep_images: bool) -> Predictions {
        let paths = Arc::new(paths);
        let inputs = {
            let paths = Arc::clone(&paths);
            (0..paths.len()).map(move |index| (index, paths[index].clone()))
        };
        let load = {
            let inner = Arc::clone(&self.inner);
            move |(index, path): (usize, PathBuf)| {
                let loaded = read_image(&path).and_then(|image| {
                    let prepared = inner.preprocess.apply(&image)?;
                    Ok(Loaded { prepared, image: keep_images.then_some(image) })
                });
                (index, loaded.map_err(Error::from))
            }
        };
        let inner = Arc::clone(&self.inner);
        let batch_size = inner.batch_size;
        let pipeline =
            Pipeline::start(inputs, 2 * batch_size, load, move |loaded, launched| inner.run_batches(loaded, launched));
        Predictions { inner: Arc::clone(&self.inner), paths, pipeline, ready: Vec::new() }
    }
}

/// One image, read and preprocessed.
struct Loaded {
    prepared: Prepared,
    image: Option<RgbImage>,
}

/// A batch the network has been given: its images' fields still on the device (or why it
/// failed), and every image the reader could not read, in order.
enum Launched {
    Batch { images: Vec<(usize, InverseTransform, Option<RgbImage>)>, fields: Result<DeviceFields>, network: Duration },
    Unread(usize, Error),
}

impl Inner {
    /// The network stage: batches of read images, launched on the device in order.
    fn run_batches(&self, loaded: &mut dyn Iterator<Item = (usize, Result<Loaded>)>, launched: &SyncSender<Launched>) {
        let mut batch: Vec<(usize, Loaded)> = Vec::with_capacity(self.batch_size);
        let mut loaded = loaded.peekable();
        while loaded.peek().is_some() {
            batch.clear();
            // a batch of readable images; unreadable ones pass through in their place
            while batch.len() < self.batch_size {
                match loaded.next() {
                    Some((index, Ok(image))) => batch.push((index, image)),
                    Some((index, Err(error))) => {
                        if !batch.is_empty() && !self.send_batch(&mut batch, launched) {
                            return;
                        }
                        if launched.send(Launched::Unread(index, error)).is_err() {
                            return;
                        }
                    }
                    None => break,
                }
            }
            if !batch.is_empty() && !self.send_batch(&mut batch, launched) {
                return;
            }
        }
    }

    /// Launches `batch` on the network and hands it on; `false` once nobody listens.
    fn send_batch(&self, batch: &mut Vec<(usize, Loaded)>, launched: &SyncSender<Launched>) -> bool {
        let prepared: Vec<&Prepared> = batch.iter().map(|(_, l)| &l.prepared).collect();
        let started = Instant::now();
        let fields = self.network.fields_on_device(&prepared);
        let network = started.elapsed();
        let images = batch.drain(..).map(|(i, l)| (i, l.prepared.transform, l.image)).collect();
        launched.send(Launched::Batch { images, fields, network }).is_ok()
    }

    /// The decoder stage for one image.
    fn finish(
        &self,
        fields: Vec<Array4<f32>>,
        transform: InverseTransform,
        image: Option<RgbImage>,
        network: Duration,
    ) -> Result<Prediction> {
        let started = Instant::now();
        let poses = self.decoder.decode(&fields)?.iter().map(|pose| transform.apply(pose)).collect();
        let timing = Timing { network, decoder: started.elapsed() };
        Ok(Prediction { poses, fields, transform, image, timing })
    }
}

/// The predictions of [`Predictor::predict_paths`], in order of the paths. Dropping it early
/// stops the other stages after the batch they are on.
pub struct Predictions {
    inner: Arc<Inner>,
    paths: Arc<Vec<PathBuf>>,
    pipeline: Pipeline<Launched>,
    /// The rest of the current batch, last image first.
    ready: Vec<(usize, Result<Prediction>)>,
}

impl Iterator for Predictions {
    type Item = (usize, Result<Prediction>);

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(next) = self.ready.pop() {
            return Some(next);
        }
        let (images, fields, network) = match self.pipeline.next()? {
            Launched::Unread(index, error) => return Some((index, Err(error))),
            Launched::Batch { images, fields, network } => (images, fields, network),
        };
        let started = Instant::now();
        let per_image = fields.and_then(DeviceFields::to_host);
        let network = (network + started.elapsed()) / images.len().max(1) as u32;
        match per_image {
            Ok(per_image) => {
                for ((index, transform, image), fields) in images.into_iter().zip(per_image).rev() {
                    let prediction = self.inner.finish(fields, transform, image, network);
                    let named = |e: Error| Error::Input {
                        what: self.paths[index].display().to_string(),
                        reason: e.to_string(),
                    };
                    self.ready.push((index, prediction.map_err(named)));
                }
            }
            Err(error) => {
                // every image of the batch fails, each naming itself
                let reason = error.to_string();
                for (index, ..) in images.into_iter().rev() {
                    let what = self.paths[index].display().to_string();
                    self.ready.push((index, Err(Error::Input { what, reason: reason.clone() })));
                }
            }
        }
        self.ready.pop()
    }
}
