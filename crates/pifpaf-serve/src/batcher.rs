//! Dynamic batching: the requests waiting for the network, grouped into batches.
//!
//! One thread owns the network's batches. It takes the oldest waiting image, then waits up to
//! `max_wait` after that image arrived for others of the same input size, up to `max_batch`
//! of them (images of other sizes wait for a batch of their own), and runs them as one
//! batch. The queue is bounded by the server's admission of requests (`queue_size` at once,
//! [`crate::Service`]), so memory stays bounded under any load. An image whose request went away (a timeout, a
//! closed connection) is dropped before it runs. A network that fails or panics fails its
//! batch's requests only; the thread goes on.

use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

use ndarray::Array4;
use pifpaf::preprocess::Prepared;
use pifpaf_nn::Network;
use tokio::sync::oneshot;

use crate::metrics::Metrics;
use crate::{Admission, ApiError};

/// How requests are batched and how many may wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchConfig {
    /// The most images in one network batch (`--max-batch`).
    pub max_batch: usize,
    /// How long the first image of a batch waits for others (`--max-wait-ms`).
    pub max_wait: Duration,
    /// The most image requests in progress at once (`--queue-size`): their bodies read,
    /// decoded, waiting for or in the network, or decoded to poses; beyond, requests are
    /// refused with 503 before their bodies are read.
    pub queue_size: usize,
}

impl Default for BatchConfig {
    fn default() -> Self {
        Self { max_batch: 4, max_wait: Duration::from_millis(10), queue_size: 32 }
    }
}

/// Every head's fields of one image, or why the network gave none.
pub(crate) type FieldsResult = Result<Vec<Array4<f32>>, ApiError>;

/// One image waiting for the network.
struct Job {
    input: Prepared,
    reply: oneshot::Sender<FieldsResult>,
    arrived: Instant,
    /// Its request's place among those in progress, held while the image waits.
    _admission: Admission,
}

/// The handle to the network's batching thread; the thread ends when the handle is dropped.
pub(crate) struct Batcher {
    sender: mpsc::Sender<Job>,
    waiting: Arc<AtomicUsize>,
}

impl Batcher {
    /// Starts the thread that runs `network` on batches.
    pub fn start(network: Network, config: BatchConfig, metrics: Arc<Metrics>) -> std::io::Result<Self> {
        let (sender, receiver) = mpsc::channel();
        let waiting = Arc::new(AtomicUsize::new(0));
        let thread = BatchThread { network, config, metrics, receiver, waiting: Arc::clone(&waiting) };
        std::thread::Builder::new().name("pifpaf-batcher".into()).spawn(move || thread.run())?;
        Ok(Self { sender, waiting })
    }

    /// Queues one preprocessed image of an admitted request; its fields come through the
    /// receiver.
    pub fn submit(&self, input: Prepared, admission: Admission) -> Result<oneshot::Receiver<FieldsResult>, ApiError> {
        self.waiting.fetch_add(1, Ordering::SeqCst);
        let (reply, receiver) = oneshot::channel();
        let job = Job { input, reply, arrived: Instant::now(), _admission: admission };
        if self.sender.send(job).is_err() {
            self.waiting.fetch_sub(1, Ordering::SeqCst);
            return Err(ApiError::Internal("the network's thread has stopped".into()));
        }
        Ok(receiver)
    }

    /// The images waiting for the network.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::SeqCst)
    }
}

struct BatchThread {
    network: Network,
    config: BatchConfig,
    metrics: Arc<Metrics>,
    receiver: mpsc::Receiver<Job>,
    waiting: Arc<AtomicUsize>,
}

impl BatchThread {
    fn run(self) {
        // images taken from the channel while a batch of another size was gathered
        let mut held: VecDeque<Job> = VecDeque::new();
        loop {
            let first = match held.pop_front() {
                Some(job) => job,
                None => match self.receiver.recv() {
                    Ok(job) => job,
                    Err(_) => return,
                },
            };
            let batch = self.gather(first, &mut held);
            self.waiting.fetch_sub(batch.len(), Ordering::SeqCst);
            self.run_batch(batch);
        }
    }

    /// `first` and the images of its size that arrive within `max_wait` of it.
    fn gather(&self, first: Job, held: &mut VecDeque<Job>) -> Vec<Job> {
        let size = |job: &Job| (job.input.width, job.input.height);
        let wanted = size(&first);
        let deadline = first.arrived + self.config.max_wait;
        let mut batch = vec![first];
        let mut index = 0;
        while index < held.len() && batch.len() < self.config.max_batch {
            match size(&held[index]) == wanted {
                true => batch.extend(held.remove(index)),
                false => index += 1,
            }
        }
        while batch.len() < self.config.max_batch {
            let Some(left) = deadline.checked_duration_since(Instant::now()) else { break };
            match self.receiver.recv_timeout(left) {
                Ok(job) if size(&job) == wanted => batch.push(job),
                Ok(job) => held.push_back(job),
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => break,
            }
        }
        batch
    }

    /// Runs one batch and answers its requests.
    fn run_batch(&self, batch: Vec<Job>) {
        let batch: Vec<Job> = batch.into_iter().filter(|job| !job.reply.is_closed()).collect();
        if batch.is_empty() {
            return;
        }
        self.metrics.batch_size.observe(batch.len() as f64);
        let inputs: Vec<&Prepared> = batch.iter().map(|job| &job.input).collect();
        let fields = catch_unwind(AssertUnwindSafe(|| self.network.fields(&inputs)));
        match fields {
            Ok(Ok(per_image)) => {
                for (job, fields) in batch.into_iter().zip(per_image) {
                    // a request gone meanwhile drops its answer
                    let _ = job.reply.send(Ok(fields));
                }
            }
            Ok(Err(error)) => {
                let error = ApiError::from_network(error);
                for job in batch {
                    let _ = job.reply.send(Err(error.clone()));
                }
            }
            Err(panic) => {
                let reason = panic_message(&*panic);
                tracing::error!("the network panicked on a batch of {}: {reason}", batch.len());
                for job in batch {
                    let _ = job.reply.send(Err(ApiError::Internal(format!("the network failed: {reason}"))));
                }
            }
        }
    }
}

/// The message a panic carried.
pub(crate) fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    match (panic.downcast_ref::<&str>(), panic.downcast_ref::<String>()) {
        (Some(message), _) => (*message).to_owned(),
        (_, Some(message)) => message.clone(),
        _ => "a panic".to_owned(),
    }
}
