//! The [`Ops`] that only follows shapes: walking a forward pass with it lists the network's
//! parameters (its `state_dict`: key, shape, and how a fresh one is drawn), from which fresh
//! initialisation and strict loading follow.

use std::collections::BTreeMap;

use crate::fresh::Fill;
use crate::ops::{conv_out, ConvSpec, Ops};
use crate::ModelError;

/// A tensor of the network's `state_dict`.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Its shape.
    pub shape: Vec<usize>,
    /// How a fresh one is filled (EdgeNets' `init_weights`).
    pub fill: Fill,
}

/// The parameters by key, recorded as the forward pass asks for them.
#[derive(Debug, Default)]
pub struct Shapes {
    /// What was recorded.
    pub params: BTreeMap<String, Param>,
}

impl Shapes {
    /// Records `key`; a key asked for twice must have one shape.
    pub fn param(&mut self, key: String, shape: &[usize], fill: Fill) -> Result<(), ModelError> {
        match self.params.get(&key) {
            Some(p) if p.shape != shape => Err(ModelError::Layout(format!(
                "`{key}` is used with shapes {:?} and {shape:?}",
                p.shape
            ))),
            Some(_) => Ok(()),
            None => {
                self.params.insert(
                    key,
                    Param {
                        shape: shape.to_vec(),
                        fill,
                    },
                );
                Ok(())
            }
        }
    }

    /// A PReLU the forward pass does not read but the checkpoints hold.
    pub fn prelu_param(&mut self, key: &str, c: usize) -> Result<(), ModelError> {
        self.param(format!("{key}.weight"), &[c], Fill::Const(0.25))
    }
}

impl Ops for Shapes {
    type T = [usize; 3];

    fn shape(&self, x: &Self::T) -> [usize; 3] {
        *x
    }

    fn conv(&mut self, key: &str, x: &Self::T, s: ConvSpec) -> Result<Self::T, ModelError> {
        let [c, h, w] = *x;
        if c != s.cin
            || s.groups == 0
            || !s.cin.is_multiple_of(s.groups)
            || !s.cout.is_multiple_of(s.groups)
        {
            return Err(ModelError::Layout(format!(
                "`{key}`: a convolution of {} to {} channels in {} groups on {c} channels",
                s.cin, s.cout, s.groups
            )));
        }
        self.param(
            format!("{key}.weight"),
            &s.weight_shape(),
            Fill::KaimingFanOut,
        )?;
        if s.bias {
            self.param(format!("{key}.bias"), &[s.cout], Fill::Zeros)?;
        }
        Ok([s.cout, s.out_len(h), s.out_len(w)])
    }

    fn conv_transpose_2x2(
        &mut self,
        key: &str,
        x: &Self::T,
        cout: usize,
    ) -> Result<Self::T, ModelError> {
        let [c, h, w] = *x;
        self.param(
            format!("{key}.weight"),
            &[c, cout, 2, 2],
            Fill::KaimingFanOut,
        )?;
        Ok([cout, 2 * h, 2 * w])
    }

    fn batch_norm(&mut self, key: &str, x: &Self::T, _eps: f64) -> Result<Self::T, ModelError> {
        let c = x[0];
        for (part, fill) in [
            ("weight", Fill::Ones),
            ("bias", Fill::Zeros),
            ("running_mean", Fill::Zeros),
            ("running_var", Fill::Ones),
        ] {
            self.param(format!("{key}.{part}"), &[c], fill)?;
        }
        Ok(*x)
    }

    fn prelu(&mut self, key: &str, x: &Self::T) -> Result<Self::T, ModelError> {
        self.prelu_param(key, x[0])?;
        Ok(*x)
    }

    fn avg_pool_3x3s2(&mut self, x: &Self::T) -> Self::T {
        let [c, h, w] = *x;
        [c, conv_out(h, 3, 2, 1, 1), conv_out(w, 3, 2, 1, 1)]
    }

    fn resize_bilinear(&mut self, x: &Self::T, h: usize, w: usize) -> Self::T {
        [x[0], h, w]
    }

    fn adaptive_avg_pool(&mut self, x: &Self::T, h: usize, w: usize) -> Self::T {
        [x[0], h, w]
    }

    fn add(&mut self, a: &Self::T, _b: &Self::T) -> Self::T {
        *a
    }

    fn mul(&mut self, a: &Self::T, _b: &Self::T) -> Self::T {
        *a
    }

    fn sigmoid(&mut self, x: &Self::T) -> Self::T {
        *x
    }

    fn concat(&mut self, xs: &[&Self::T]) -> Self::T {
        let first = xs.first().map_or([0; 3], |x| **x);
        [xs.iter().map(|x| x[0]).sum(), first[1], first[2]]
    }

    fn gather_channels(&mut self, x: &Self::T, order: &[usize]) -> Self::T {
        [order.len(), x[1], x[2]]
    }
}
