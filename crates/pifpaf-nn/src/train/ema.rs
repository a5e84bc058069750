//! Model averaging (paper Sec. V-C; openpifpaf `Trainer.step_ema`): an exponential moving
//! average of the parameters, `ema ← (1 - decay) ema + decay p` after every optimizer step,
//! used for validation and the saved checkpoint. As in openpifpaf it covers the trained
//! parameters, not the BatchNorm running statistics, and restarts from the parameters at every
//! epoch.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;

use crate::Shell;

/// The averaged parameters, flattened, by parameter id.
pub struct Ema {
    decay: f64,
    values: HashMap<ParamId, Tensor<1>>,
}

impl Ema {
    /// An average that starts at `shell`'s trainable parameters.
    pub fn new(shell: &Shell, decay: f64) -> Self {
        let mut collect = Collect { values: HashMap::new() };
        shell.visit(&mut collect);
        Self { decay, values: collect.values }
    }

    /// Moves the average towards `shell`'s parameters.
    pub fn update(&mut self, shell: &Shell) {
        let mut collect = Collect { values: HashMap::new() };
        shell.visit(&mut collect);
        for (id, value) in collect.values {
            if let Some(average) = self.values.remove(&id) {
                self.values.insert(id, average * (1.0 - self.decay) + value * self.decay);
            }
        }
    }

    /// `shell` with its trainable parameters replaced by their averages.
    pub fn apply(&self, shell: Shell) -> Shell {
        shell.map(&mut Replace { values: &self.values })
    }
}

/// Collects the trainable (gradient-requiring) float parameters, detached and flattened.
struct Collect {
    values: HashMap<ParamId, Tensor<1>>,
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val();
        if value.is_require_grad() {
            let n = value.shape().num_elements();
            self.values.insert(param.id, value.detach().without_autodiff().reshape([n]));
        }
    }
}

struct Replace<'a> {
    values: &'a HashMap<ParamId, Tensor<1>>,
}

impl ModuleMapper for Replace<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(average) = self.values.get(&param.id) else { return param };
        param.map(|value| {
            let replaced = average.clone().reshape(value.shape()).to_device(&value.device().inner());
            match value.is_autodiff() {
                true => replaced.autodiff().set_require_grad(value.is_require_grad()),
                false => replaced,
            }
        })
    }
}
