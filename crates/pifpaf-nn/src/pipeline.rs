//! The three overlapping stages that every image and frame stream runs through — `predict`,
//! `eval` and `video` alike: a thread reads, decodes and preprocesses the inputs in order; a
//! thread runs the network on them (in batches, or frame after frame with a tracking network's
//! feature cache) and leaves the fields on the device; the caller's thread, iterating, copies
//! each output's fields to the host and decodes them while the network runs the next.

use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// A running pipeline: iterating gives the network stage's outputs, in order. Dropping it
/// stops the other stages after the item they are on, and waits for them.
pub(crate) struct Pipeline<Out> {
    outputs: Receiver<Out>,
    threads: Vec<JoinHandle<()>>,
}

impl<Out: Send + 'static> Pipeline<Out> {
    /// Starts the reader stage (`load` on each of `inputs`, `read_ahead` ahead of the network)
    /// and the network stage (`run`, which takes the loaded items from its iterator as it
    /// wants them and sends its outputs; it should stop when a send fails).
    pub(crate) fn start<In, Loaded>(
        inputs: impl Iterator<Item = In> + Send + 'static,
        read_ahead: usize,
        load: impl Fn(In) -> Loaded + Send + 'static,
        run: impl FnOnce(&mut dyn Iterator<Item = Loaded>, &SyncSender<Out>) + Send + 'static,
    ) -> Self
    where
        Loaded: Send + 'static,
    {
        let (loaded_tx, loaded_rx) = sync_channel::<Loaded>(read_ahead.max(1));
        let (outputs_tx, outputs) = sync_channel::<Out>(1);
        let reader = std::thread::spawn(move || {
            for input in inputs {
                if loaded_tx.send(load(input)).is_err() {
                    return;
                }
            }
        });
        let network = std::thread::spawn(move || run(&mut loaded_rx.into_iter(), &outputs_tx));
        Self { outputs, threads: vec![reader, network] }
    }
}

impl<Out> Iterator for Pipeline<Out> {
    type Item = Out;

    fn next(&mut self) -> Option<Out> {
        let next = self.outputs.recv().ok();
        if next.is_none() {
            // the stream is over: a stage that panicked panics here, not a quietly short stream
            for thread in self.threads.drain(..) {
                if let Err(panic) = thread.join() {
                    std::panic::resume_unwind(panic);
                }
            }
        }
        next
    }
}

impl<Out> Drop for Pipeline<Out> {
    fn drop(&mut self) {
        // close the outputs so that the network stage stops, then wait for both stages
        let (_, closed) = sync_channel(0);
        drop(std::mem::replace(&mut self.outputs, closed));
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}
