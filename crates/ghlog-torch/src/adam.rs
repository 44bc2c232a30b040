//! Adam (Kingma and Ba) as PyTorch's `torch.optim.Adam` computes it (betas 0.9 and 0.999,
//! eps 1e-8, no weight decay), with its state in tensors that a checkpoint saves: the moments
//! per parameter key and the step count.

use std::collections::BTreeMap;

use tch::Tensor;

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// The optimizer state.
#[derive(Debug, Default)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// Steps taken.
    pub steps: u64,
    /// First moments, by parameter key.
    pub exp_avg: BTreeMap<String, Tensor>,
    /// Second moments, by parameter key.
    pub exp_avg_sq: BTreeMap<String, Tensor>,
}

impl Adam {
    /// Fresh state at `lr`.
    pub fn new(lr: f64) -> Self {
        Self {
            lr,
            ..Self::default()
        }
    }

    /// One update of every parameter that has a gradient; the gradients are then cleared.
    pub fn step<'a>(&mut self, params: impl Iterator<Item = (&'a String, &'a Tensor)>) {
        self.steps += 1;
        let t = self.steps as i32;
        let bc1 = 1.0 - BETA1.powi(t);
        let bc2 = 1.0 - BETA2.powi(t);
        let step_size = self.lr / bc1;
        let bc2_sqrt = bc2.sqrt();
        tch::no_grad(|| {
            for (key, p) in params {
                let mut g = p.grad();
                if !g.defined() {
                    continue;
                }
                let m = self
                    .exp_avg
                    .entry(key.clone())
                    .or_insert_with(|| p.zeros_like());
                let _ = m.lerp_(&g, 1.0 - BETA1);
                let v = self
                    .exp_avg_sq
                    .entry(key.clone())
                    .or_insert_with(|| p.zeros_like());
                *v *= BETA2;
                *v += &g * &g * (1.0 - BETA2);
                let denom = v.sqrt() / bc2_sqrt + EPS;
                let mut p = p.shallow_clone();
                let _ = p.addcdiv_(&(&*m * -step_size), &denom);
                let _ = g.zero_();
            }
        });
    }
}
