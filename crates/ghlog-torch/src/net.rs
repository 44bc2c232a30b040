//! ESPNetv2 in MS2PL's layout (the auxiliary decoder on the 1/4-scale features) as libtorch
//! operations, over a `state_dict` under EdgeNets' key names: the same computation as
//! `ghlog_train::espnetv2::EspNetV2` (a test holds the two equal), here so that libtorch's
//! own autograd differentiates it.

use std::cell::Cell;
use std::collections::BTreeMap;

use ghlog_train::espnetv2::{self, eesp_dilations, encoder_widths, pyramid_sizes, shuffle_order};
use ghlog_train::layers::ConvSpec;
use tch::{Device, Kind, Tensor};

const EPS: f64 = 1e-5;
/// PyTorch's batch-norm momentum.
const MOMENTUM: f64 = 0.1;
const PYRAMID_SCALES: [f64; 5] = [2.0, 1.5, 1.0, 0.5, 0.1];
const R_LIM: [usize; 5] = [13, 11, 9, 9, 7];
const PROJ: usize = 16;

/// The outputs of a forward pass.
#[derive(Debug)]
pub struct Outputs {
    /// Main logits `[N, classes, H, W]`.
    pub out: Tensor,
    /// Auxiliary logits `[N, classes, H, W]`.
    pub aux: Tensor,
    /// The main decoder's last features `[N, 16, H/2, W/2]`.
    pub feat: Tensor,
}

/// The network: its tensors by key.
#[derive(Debug)]
pub struct Net {
    widths: [usize; 4],
    classes: usize,
    tensors: BTreeMap<String, Tensor>,
    /// Batch norm normalises by the batch and updates its running statistics (set by each
    /// forward pass).
    training: Cell<bool>,
    /// The channel shuffle of the pyramid merge, as indices on the device.
    shuffle: Tensor,
}

/// Why a `state_dict` does not make the network.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// Not an ESPNetv2 scale.
    #[error("ESPNetv2 scale {0} is not one of 0.5, 1.0, 1.25, 1.5, 2.0")]
    Scale(f32),
    /// Only MS2PL's layout trains here.
    #[error("the libtorch engine trains MS2PL's ESPNetv2 (with the auxiliary decoder)")]
    Variant,
    /// A key the network needs is absent (the forward pass's message).
    #[error("the weights do not make the network: {0}")]
    Missing(String),
}

/// Whether a key is a batch-norm running statistic (a buffer, not trained).
pub fn is_buffer(key: &str) -> bool {
    key.ends_with(".running_mean") || key.ends_with(".running_var")
}

impl Net {
    /// The network of `config` from `weights` on `device`; parameters require gradients.
    pub fn new(
        config: espnetv2::Config,
        weights: &ghlog_train::fresh::Tensors,
        device: Device,
    ) -> Result<Self, NetError> {
        let widths = encoder_widths(config.scale).ok_or(NetError::Scale(config.scale))?;
        if config.variant != espnetv2::Variant::Ms2pl {
            return Err(NetError::Variant);
        }
        let order: Vec<i64> = shuffle_order(5 * PROJ, 5)
            .iter()
            .map(|&i| i as i64)
            .collect();
        let mut tensors = BTreeMap::new();
        for (k, (shape, values)) in weights {
            let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
            let t = Tensor::from_slice(values).reshape(&dims).to_device(device);
            let t = if is_buffer(k) {
                t
            } else {
                t.set_requires_grad(true)
            };
            tensors.insert(k.clone(), t);
        }
        let net = Self {
            widths,
            classes: config.classes,
            tensors,
            training: Cell::new(false),
            shuffle: Tensor::from_slice(&order).to_device(device),
        };
        net.check(device)?;
        Ok(net)
    }

    /// Every key the forward pass reads must be there: an eval-mode pass at 32x32 without
    /// gradients reads them all (a missing one is a bug of ghlog's, named in the error).
    fn check(&self, device: Device) -> Result<(), NetError> {
        let x = Tensor::zeros([1, 3, 32, 32], (Kind::Float, device));
        let pass = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            tch::no_grad(|| {
                self.forward(&x, false);
            })
        }));
        pass.map_err(|p| {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            NetError::Missing(msg)
        })
    }

    /// The tensors, by key (parameters and running statistics).
    pub fn tensors(&self) -> &BTreeMap<String, Tensor> {
        &self.tensors
    }

    /// The trainable parameters, by key.
    pub fn parameters(&self) -> impl Iterator<Item = (&String, &Tensor)> {
        self.tensors.iter().filter(|(k, _)| !is_buffer(k))
    }

    fn t(&self, key: &str) -> &Tensor {
        match self.tensors.get(key) {
            Some(t) => t,
            // `check()` ran every lookup when the network was built.
            None => panic!("no tensor `{key}` in the weights"),
        }
    }

    fn opt(&self, key: &str) -> Option<&Tensor> {
        self.tensors.get(key)
    }

    fn conv(&self, key: &str, x: &Tensor, s: ConvSpec) -> Tensor {
        let p = (s.dilation * (s.k - 1) / 2) as i64;
        let (st, d) = (s.stride as i64, s.dilation as i64);
        x.conv2d(
            self.t(&format!("{key}.weight")),
            self.opt(&format!("{key}.bias")),
            [st, st],
            [p, p],
            [d, d],
            s.groups as i64,
        )
    }

    fn bn(&self, key: &str, x: &Tensor) -> Tensor {
        x.batch_norm(
            Some(self.t(&format!("{key}.weight"))),
            Some(self.t(&format!("{key}.bias"))),
            Some(self.t(&format!("{key}.running_mean"))),
            Some(self.t(&format!("{key}.running_var"))),
            self.training.get(),
            MOMENTUM,
            EPS,
            true,
        )
    }

    fn prelu(&self, key: &str, x: &Tensor) -> Tensor {
        x.prelu(self.t(&format!("{key}.weight")))
    }

    /// Conv, BN and (with `act`) PReLU, named `.conv/.bn/.act` (`named`) or `.cbr.0/1/2`.
    fn cbr(&self, key: &str, named: bool, x: &Tensor, s: ConvSpec, act: bool) -> Tensor {
        let (c, b, a) = if named {
            ("conv", "bn", "act")
        } else {
            ("cbr.0", "cbr.1", "cbr.2")
        };
        let y = self.bn(
            &format!("{key}.{b}"),
            &self.conv(&format!("{key}.{c}"), x, s),
        );
        if act {
            self.prelu(&format!("{key}.{a}"), &y)
        } else {
            y
        }
    }

    fn br(&self, bn: &str, act: &str, x: &Tensor) -> Tensor {
        self.prelu(act, &self.bn(bn, x))
    }

    fn eesp(
        &self,
        key: &str,
        x: &Tensor,
        nin: usize,
        nout: usize,
        stride: usize,
        r_lim: usize,
    ) -> Tensor {
        let n = nout / 4;
        let o = self.cbr(
            &format!("{key}.proj_1x1"),
            true,
            x,
            ConvSpec::new(nin, n, 1).groups(4),
            true,
        );
        let mut outs: Vec<Tensor> = Vec::with_capacity(4);
        for (i, &d) in eesp_dilations(r_lim).iter().enumerate() {
            let y = self.conv(
                &format!("{key}.spp_dw.{i}.conv"),
                &o,
                ConvSpec::new(n, n, 3).stride(stride).dilation(d).groups(n),
            );
            let y = match outs.last() {
                Some(prev) => y + prev,
                None => y,
            };
            outs.push(y);
        }
        let cat = self.br(
            &format!("{key}.br_after_cat.bn"),
            &format!("{key}.br_after_cat.act"),
            &Tensor::cat(&outs, 1),
        );
        let e = self.cbr(
            &format!("{key}.conv_1x1_exp"),
            true,
            &cat,
            ConvSpec::new(nout, nout, 1).groups(4),
            false,
        );
        if stride == 2 {
            return e;
        }
        self.prelu(&format!("{key}.module_act"), &(e + x))
    }

    #[allow(
        clippy::indexing_slicing,
        reason = "the network's tensors are NCHW: `size()` has four entries"
    )]
    fn down(
        &self,
        key: &str,
        x: &Tensor,
        image: &Tensor,
        nin: usize,
        nout: usize,
        r_lim: usize,
    ) -> Tensor {
        let avg = avg_pool_3x3s2(x);
        let eesp = self.eesp(&format!("{key}.eesp"), x, nin, nout - nin, 2, r_lim);
        let h = avg.size()[2];
        let out = Tensor::cat(&[avg, eesp], 1);
        let mut reinf = image.shallow_clone();
        while reinf.size()[2] > h {
            reinf = avg_pool_3x3s2(&reinf);
        }
        let reinf = self.cbr(
            &format!("{key}.inp_reinf.0"),
            true,
            &reinf,
            ConvSpec::new(3, 3, 3),
            true,
        );
        let reinf = self.cbr(
            &format!("{key}.inp_reinf.1"),
            true,
            &reinf,
            ConvSpec::new(3, nout, 1),
            false,
        );
        self.prelu(&format!("{key}.act"), &(out + reinf))
    }

    /// Efficient pyramid pooling: the output and the features before the last 1x1 conv.
    #[allow(
        clippy::indexing_slicing,
        reason = "the network's tensors are NCHW: `size()` has four entries"
    )]
    fn pyramid(
        &self,
        key: &str,
        x: &Tensor,
        nin: usize,
        nout: usize,
        last_br: bool,
    ) -> (Tensor, Tensor) {
        let x = self.cbr(
            &format!("{key}.projection_layer"),
            false,
            x,
            ConvSpec::new(nin, PROJ, 1),
            true,
        );
        let size = x.size();
        let (h, w) = (size[2], size[3]);
        let mut levels = Vec::with_capacity(5);
        for (i, ((hs, ws), s)) in pyramid_sizes(h as usize, w as usize)
            .into_iter()
            .zip(PYRAMID_SCALES)
            .enumerate()
        {
            let stage = format!("{key}.stages.{i}");
            let spec = ConvSpec::new(PROJ, PROJ, 3).groups(PROJ);
            let (hs, ws) = (hs as i64, ws as i64);
            let y = if s > 1.0 {
                let up = resize_bilinear(&x, hs, ws);
                self.conv(&stage, &up, spec).adaptive_avg_pool2d([h, w])
            } else if s < 1.0 {
                let down = x.adaptive_avg_pool2d([hs, ws]);
                resize_bilinear(&self.conv(&stage, &down, spec), h, w)
            } else {
                self.conv(&stage, &x, spec)
            };
            levels.push(y);
        }
        let cat = self.br(
            &format!("{key}.merge_layer.0.br.0"),
            &format!("{key}.merge_layer.0.br.1"),
            &Tensor::cat(&levels, 1),
        );
        let cat = cat.index_select(1, &self.shuffle);
        let feat = self.cbr(
            &format!("{key}.merge_layer.2"),
            false,
            &cat,
            ConvSpec::new(5 * PROJ, PROJ, 3).groups(PROJ),
            true,
        );
        let out = self.conv(
            &format!("{key}.merge_layer.3"),
            &feat,
            ConvSpec::new(PROJ, nout, 1),
        );
        let out = if last_br {
            self.br(&format!("{key}.br.br.0"), &format!("{key}.br.br.1"), &out)
        } else {
            out
        };
        (out, feat)
    }

    fn merge(&self, key: &str, x: &Tensor, nin: usize, nout: usize) -> Tensor {
        let wt = self
            .conv(
                &format!("{key}.wt_layer.1"),
                &x.adaptive_avg_pool2d([1, 1]),
                ConvSpec::new(nin, nout, 1),
            )
            .sigmoid();
        let y = self.cbr(
            &format!("{key}.expansion_layer"),
            false,
            x,
            ConvSpec::new(nin, nout, 3).groups(gcd(nin, nout)),
            true,
        );
        y * wt
    }

    /// Forward pass on `[N, 3, H, W]` (H and W multiples of 32), batch norm in training mode
    /// (batch statistics, running statistics updated) or eval mode.
    #[allow(
        clippy::indexing_slicing,
        reason = "the network's tensors are NCHW: `size()` has four entries"
    )]
    pub fn forward(&self, x: &Tensor, training: bool) -> Outputs {
        self.training.set(training);
        let [c1, c2, c3, c4] = self.widths;
        let size = x.size();
        let (h, w) = (size[2], size[3]);
        let l1 = self.cbr(
            "base_net.level1",
            true,
            x,
            ConvSpec::new(3, c1, 3).stride(2),
            true,
        );
        let l2 = self.down("base_net.level2_0", &l1, x, c1, c2, R_LIM[0]);
        let mut l3 = self.down("base_net.level3_0", &l2, x, c2, c3, R_LIM[1]);
        for i in 0..3 {
            l3 = self.eesp(&format!("base_net.level3.{i}"), &l3, c3, c3, 1, R_LIM[2]);
        }
        let mut l4 = self.down("base_net.level4_0", &l3, x, c3, c4, R_LIM[3]);
        for i in 0..7 {
            l4 = self.eesp(&format!("base_net.level4.{i}"), &l4, c4, c4, 1, R_LIM[4]);
        }
        let up2 = |t: &Tensor| {
            let s = t.size();
            resize_bilinear(t, 2 * s[2], 2 * s[3])
        };
        let dec = [64, 48, 32, self.classes];
        let (d, _) = self.pyramid("bu_dec_l1", &l4, c4, dec[0], true);
        let d = self.br(
            "bu_br_l2.0",
            "bu_br_l2.1",
            &(up2(&d) + self.merge("merge_enc_dec_l2", &l3, c3, dec[0])),
        );
        let (d, _) = self.pyramid("bu_dec_l2", &d, dec[0], dec[1], true);
        let d = self.br(
            "bu_br_l3.0",
            "bu_br_l3.1",
            &(up2(&d) + self.merge("merge_enc_dec_l3", &l2, c2, dec[1])),
        );
        let (d3, _) = self.pyramid("bu_dec_l3", &d, dec[1], dec[2], true);
        let (aux, _) = self.pyramid("aux_decoder", &d3, dec[2], self.classes, false);
        let d = self.br(
            "bu_br_l4.0",
            "bu_br_l4.1",
            &(up2(&d3) + self.merge("merge_enc_dec_l4", &l1, c1, dec[2])),
        );
        let (out, feat) = self.pyramid("bu_dec_l4", &d, dec[2], dec[3], false);
        Outputs {
            out: resize_bilinear(&out, h, w),
            aux: resize_bilinear(&aux, h, w),
            feat,
        }
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// `AvgPool2d(3, stride 2, padding 1)`, `count_include_pad=True`.
fn avg_pool_3x3s2(x: &Tensor) -> Tensor {
    x.avg_pool2d([3, 3], [2, 2], [1, 1], false, true, None::<i64>)
}

/// Bilinear resize with `align_corners=True` (none when the size is already `h x w`).
#[allow(
    clippy::indexing_slicing,
    reason = "the network's tensors are NCHW: `size()` has four entries"
)]
pub fn resize_bilinear(x: &Tensor, h: i64, w: i64) -> Tensor {
    let s = x.size();
    if s[2] == h && s[3] == w {
        return x.shallow_clone();
    }
    x.upsample_bilinear2d([h, w], true, None::<f64>, None::<f64>)
}

/// A host array as a tensor of `shape` on `device`.
pub fn tensor(values: &[f32], shape: &[usize], device: Device) -> Tensor {
    let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Tensor::from_slice(values).reshape(&dims).to_device(device)
}

/// A tensor as a host array (`f32`, contiguous).
pub fn host(t: &Tensor) -> Vec<f32> {
    let t = t.to_kind(Kind::Float).to_device(Device::Cpu).contiguous();
    let mut out = vec![0.0f32; t.numel()];
    t.copy_data(&mut out, t.numel());
    out
}
