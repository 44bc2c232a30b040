//! The pure-Rust engine: the burn modules of [`crate::espnetv2`] with burn's autodiff and Adam,
//! on the `flex` CPU backend (or wgpu), checkpointed as burnpack records.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use crate::checkpoint::{save_optim, save_record};
use crate::engine::{Batch, Engine, Images, Start, StepFigures};
use crate::error::{ck_err, TrainError};
use crate::espnetv2::EspNetV2;
use crate::layers::Init;
use crate::loss::{rect_loss, Targets};
use crate::relabel::{eval_batch, EvalOut};
use crate::weights::Weights;

/// burn on a device with autodiff.
pub struct FlexEngine {
    device: Device,
    model: EspNetV2,
    optim: ModuleOptimizer,
    lr: f64,
}

impl FlexEngine {
    /// The network of `start` on `device` (an autodiff device).
    pub fn new(start: Start, device: Device) -> Result<Self, TrainError> {
        let weights = Weights::from_tensors(Path::new("initial weights"), start.weights);
        let model = EspNetV2::new(&Init::new(device.clone(), Some(&weights)), start.config)?;
        weights.check_all_taken()?;
        Ok(Self {
            device,
            model,
            optim: AdamConfig::new().with_epsilon(1e-8).init(),
            lr: start.lr,
        })
    }
}

impl Engine for FlexEngine {
    fn name(&self) -> &'static str {
        "burn"
    }

    fn parameters(&self) -> usize {
        self.model.num_params()
    }

    fn step(&mut self, b: &Batch, weighting: bool) -> Result<StepFigures, TrainError> {
        let t0 = Instant::now();
        let xt = Tensor::<4>::from_data(
            TensorData::new(b.x.clone(), [b.n, 3, b.h, b.w]),
            &self.device,
        );
        let targets = Targets::new(&b.labels, b.n, b.h, b.w, &self.device);
        let o = self.model.forward(xt);
        let t1 = Instant::now();
        let loss = rect_loss(o.out, o.aux, &targets, weighting);
        let value = loss.clone().into_scalar::<f32>();
        let t2 = Instant::now();
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        let t3 = Instant::now();
        self.model = self.optim.step(self.lr, self.model.clone(), grads);
        let t4 = Instant::now();
        Ok(StepFigures::timed(value, [t0, t1, t2, t3, t4]))
    }

    fn eval(&self, images: Images, want_feat: bool) -> Result<EvalOut, TrainError> {
        Ok(eval_batch(&self.model.valid(), images, want_feat)?)
    }

    fn file_extension(&self) -> &'static str {
        "bpk"
    }

    fn save(&self, model: &Path, optim: &Path) -> Result<(), TrainError> {
        save_record(&self.model, model)?;
        save_optim(&self.optim, optim)
    }

    fn load(&mut self, model: &Path, optim: &Path) -> Result<(), TrainError> {
        let record =
            burn::store::ModuleRecord::load(model).map_err(|e| ck_err(model, format!("{e:?}")))?;
        self.model = self
            .model
            .clone()
            .try_load_record(record)
            .map_err(|e| ck_err(model, format!("{e:?}")))?;
        let fresh = AdamConfig::new().with_epsilon(1e-8).init();
        self.optim = fresh
            .load(optim)
            .map_err(|e| ck_err(optim, format!("{e:?}")))?;
        Ok(())
    }

    fn network(&self) -> Result<EspNetV2, TrainError> {
        Ok(self.model.valid())
    }
}
