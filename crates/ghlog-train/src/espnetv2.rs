//! ESPNetv2 for semantic segmentation (Mehta et al., CVPR 2019), as in sacmehta/EdgeNets
//! `ESPNetv2Segmentation`, and the MS2PL variant with an auxiliary decoder (the paper's
//! appendix A; ShigemichiMatsuzaki/EdgeNets): EESP units with their dilation rates, strided EESP
//! with input reinforcement, efficient pyramid pooling, the bottom-up decoder.

use burn::nn::conv::Conv2d;
use burn::nn::PRelu;
use burn::prelude::*;

use crate::export::{OnnxBuilder, Value};
use crate::layers::{avg_pool_3x3s2, conv, prelu, resize_bilinear, Br, Cbr, ConvSpec, Init, Keys};
use crate::ModelError;

const EPS: f64 = 1e-5;
/// Pyramid scales of `EfficientPyrPool`, in channel-concatenation order.
const PYRAMID_SCALES: [f64; 5] = [2.0, 1.5, 1.0, 0.5, 0.1];

/// Encoder widths `[level1, level2, level3, level4]` for a network scale `s` (EdgeNets'
/// `espnetv2_config`).
pub fn encoder_widths(s: f32) -> Option<[usize; 4]> {
    let table: [(f32, [usize; 4]); 5] = [
        (0.5, [16, 32, 64, 128]),
        (1.0, [32, 64, 128, 256]),
        (1.25, [32, 80, 160, 320]),
        (1.5, [32, 96, 192, 384]),
        (2.0, [32, 128, 256, 512]),
    ];
    table
        .iter()
        .find(|(k, _)| (k - s).abs() < 1e-6)
        .map(|(_, w)| *w)
}

/// Which code base's decoder layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// sacmehta/EdgeNets: pyramid projection `min(classes / 2, 16)`, a bias on the last 1x1
    /// convolution, no auxiliary decoder.
    EdgeNets,
    /// MS2PL's fork: projection 16, no biases, an auxiliary decoder on the 1/4-scale features.
    Ms2pl,
}

/// The network's configuration.
#[derive(Debug, Clone, Copy)]
pub struct Config {
    /// Network scale (0.5, 1.0, 1.25, 1.5, 2.0).
    pub scale: f32,
    /// Output classes.
    pub classes: usize,
    /// Decoder layout.
    pub variant: Variant,
}

/// Kernel-size limits of the strided units (level2_0, level3_0, level4_0) and of the
/// stride-1 units of level 3 and 4.
const R_LIM: [usize; 5] = [13, 11, 9, 9, 7];

/// Dilations of the four EESP branches: kernel sizes 3, 5, 7, 9, those above `r_lim` set to 3,
/// sorted, `d = (k - 1) / 2`.
pub fn eesp_dilations(r_lim: usize) -> [usize; 4] {
    let mut k = [3, 5, 7, 9].map(|k| if k <= r_lim { k } else { 3 });
    k.sort_unstable();
    k.map(|k| (k - 1) / 2)
}

/// Extremely efficient spatial pyramid unit.
#[derive(Module, Debug)]
pub struct Eesp {
    proj_1x1: Cbr,
    spp_dw: Vec<Conv2d>,
    br_after_cat: Br,
    conv_1x1_exp: Cbr,
    module_act: PRelu,
    #[module(skip)]
    stride: usize,
}

impl Eesp {
    fn new(
        init: &Init,
        key: &str,
        nin: usize,
        nout: usize,
        stride: usize,
        r_lim: usize,
    ) -> Result<Self, ModelError> {
        let n = nout / 4;
        let spp_dw = eesp_dilations(r_lim)
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                conv(
                    init,
                    &format!("{key}.spp_dw.{i}.conv"),
                    ConvSpec::new(n, n, 3).stride(stride).dilation(d).groups(n),
                )
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            proj_1x1: Cbr::new(
                init,
                &format!("{key}.proj_1x1"),
                Keys::Named,
                ConvSpec::new(nin, n, 1).groups(4),
                true,
                EPS,
            )?,
            spp_dw,
            br_after_cat: Br::new(
                init,
                &format!("{key}.br_after_cat.bn"),
                &format!("{key}.br_after_cat.act"),
                nout,
                EPS,
            )?,
            conv_1x1_exp: Cbr::new(
                init,
                &format!("{key}.conv_1x1_exp"),
                Keys::Named,
                ConvSpec::new(nout, nout, 1).groups(4),
                false,
                EPS,
            )?,
            // Present (and loaded) in strided units too, where it is never called.
            module_act: prelu(init, &format!("{key}.module_act"), nout)?,
            stride,
        })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let o = self.proj_1x1.forward(x.clone());
        let mut outs: Vec<Tensor<4>> = Vec::with_capacity(4);
        for b in &self.spp_dw {
            let y = b.forward(o.clone());
            let y = match outs.last() {
                Some(prev) => y + prev.clone(),
                None => y,
            };
            outs.push(y);
        }
        let e = self
            .conv_1x1_exp
            .forward(self.br_after_cat.forward(Tensor::cat(outs, 1)));
        if self.stride == 2 {
            return e;
        }
        self.module_act.forward(e + x)
    }

    fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<Value, ModelError> {
        let o = self.proj_1x1.onnx(b, x)?;
        let mut outs: Vec<Value> = Vec::with_capacity(4);
        for c in &self.spp_dw {
            let y = b.conv(&o, c)?;
            let y = match outs.last() {
                Some(prev) => b.add(&y, prev),
                None => y,
            };
            outs.push(y);
        }
        let refs: Vec<&Value> = outs.iter().collect();
        let cat = b.concat(&refs);
        let cat = self.br_after_cat.onnx(b, &cat)?;
        let e = self.conv_1x1_exp.onnx(b, &cat)?;
        if self.stride == 2 {
            return Ok(e);
        }
        let s = b.add(&e, x);
        b.prelu(&s, &self.module_act)
    }
}

/// Strided EESP beside an average pool, with input reinforcement from the image.
#[derive(Module, Debug)]
pub struct DownSampler {
    eesp: Eesp,
    inp_reinf: Vec<Cbr>,
    act: PRelu,
}

impl DownSampler {
    fn new(
        init: &Init,
        key: &str,
        nin: usize,
        nout: usize,
        r_lim: usize,
    ) -> Result<Self, ModelError> {
        Ok(Self {
            eesp: Eesp::new(init, &format!("{key}.eesp"), nin, nout - nin, 2, r_lim)?,
            inp_reinf: vec![
                Cbr::new(
                    init,
                    &format!("{key}.inp_reinf.0"),
                    Keys::Named,
                    ConvSpec::new(3, 3, 3),
                    true,
                    EPS,
                )?,
                Cbr::new(
                    init,
                    &format!("{key}.inp_reinf.1"),
                    Keys::Named,
                    ConvSpec::new(3, nout, 1),
                    false,
                    EPS,
                )?,
            ],
            act: prelu(init, &format!("{key}.act"), nout)?,
        })
    }

    fn forward(&self, x: Tensor<4>, image: &Tensor<4>) -> Tensor<4> {
        let avg = avg_pool_3x3s2(x.clone());
        let eesp = self.eesp.forward(x);
        let [_, _, h, _] = avg.dims();
        let out = Tensor::cat(vec![avg, eesp], 1);
        let mut reinf = image.clone();
        while reinf.dims()[2] > h {
            reinf = avg_pool_3x3s2(reinf);
        }
        for l in &self.inp_reinf {
            reinf = l.forward(reinf);
        }
        self.act.forward(out + reinf)
    }

    fn onnx(&self, b: &mut OnnxBuilder, x: &Value, image: &Value) -> Result<Value, ModelError> {
        let avg = b.avg_pool_3x3s2(x);
        let eesp = self.eesp.onnx(b, x)?;
        let out = b.concat(&[&avg, &eesp]);
        let mut reinf = image.clone();
        while reinf.h > avg.h {
            reinf = b.avg_pool_3x3s2(&reinf);
        }
        for l in &self.inp_reinf {
            reinf = l.onnx(b, &reinf)?;
        }
        let s = b.add(&out, &reinf);
        b.prelu(&s, &self.act)
    }
}

/// The pyramid sizes of `EfficientPyrPool` at `h x w` (float64 as in Python, at least 5).
pub fn pyramid_sizes(h: usize, w: usize) -> [(usize, usize); 5] {
    PYRAMID_SCALES.map(|s| {
        (
            ((h as f64 * s).ceil() as usize).max(5),
            ((w as f64 * s).ceil() as usize).max(5),
        )
    })
}

/// Channel shuffle with `groups`: output channel `j * groups + i` is input channel
/// `i * (c / groups) + j`.
pub fn shuffle_order(c: usize, groups: usize) -> Vec<usize> {
    let per = c / groups;
    (0..c).map(|n| (n % groups) * per + n / groups).collect()
}

/// Efficient pyramid pooling.
#[derive(Module, Debug)]
pub struct PyramidPool {
    projection_layer: Cbr,
    stages: Vec<Conv2d>,
    merge_br: Br,
    merge_cbr: Cbr,
    merge_conv: Conv2d,
    br: Option<Br>,
}

impl PyramidPool {
    fn new(
        init: &Init,
        key: &str,
        nin: usize,
        proj: usize,
        nout: usize,
        last_br: bool,
        last_bias: bool,
    ) -> Result<Self, ModelError> {
        let stages = (0..5)
            .map(|i| {
                conv(
                    init,
                    &format!("{key}.stages.{i}"),
                    ConvSpec::new(proj, proj, 3).groups(proj),
                )
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            projection_layer: Cbr::new(
                init,
                &format!("{key}.projection_layer"),
                Keys::Sequential,
                ConvSpec::new(nin, proj, 1),
                true,
                EPS,
            )?,
            stages,
            merge_br: Br::new(
                init,
                &format!("{key}.merge_layer.0.br.0"),
                &format!("{key}.merge_layer.0.br.1"),
                5 * proj,
                EPS,
            )?,
            merge_cbr: Cbr::new(
                init,
                &format!("{key}.merge_layer.2"),
                Keys::Sequential,
                ConvSpec::new(5 * proj, proj, 3).groups(proj),
                true,
                EPS,
            )?,
            merge_conv: conv(
                init,
                &format!("{key}.merge_layer.3"),
                ConvSpec::new(proj, nout, 1).bias(last_bias),
            )?,
            br: if last_br {
                Some(Br::new(
                    init,
                    &format!("{key}.br.br.0"),
                    &format!("{key}.br.br.1"),
                    nout,
                    EPS,
                )?)
            } else {
                None
            },
        })
    }

    /// Returns the output and the `proj`-channel features before the last 1x1 convolution
    /// (what MS2PL's hooks capture as `main_feat` / `aux_feat`).
    fn forward(&self, x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let x = self.projection_layer.forward(x);
        let [_, c, h, w] = x.dims();
        let mut levels = Vec::with_capacity(5);
        for ((stage, (hs, ws)), s) in self
            .stages
            .iter()
            .zip(pyramid_sizes(h, w))
            .zip(PYRAMID_SCALES)
        {
            let y = if s > 1.0 {
                let y = stage.forward(resize_bilinear(x.clone(), hs, ws));
                burn::tensor::module::adaptive_avg_pool2d(y, [h, w])
            } else if s < 1.0 {
                let y = burn::tensor::module::adaptive_avg_pool2d(x.clone(), [hs, ws]);
                resize_bilinear(stage.forward(y), h, w)
            } else {
                stage.forward(x.clone())
            };
            levels.push(y);
        }
        let cat = self.merge_br.forward(Tensor::cat(levels, 1));
        let order: Vec<i64> = shuffle_order(5 * c, 5).iter().map(|&i| i as i64).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(order, [5 * c]), &cat.device());
        let feat = self.merge_cbr.forward(cat.select(1, idx));
        let out = self.merge_conv.forward(feat.clone());
        let out = match &self.br {
            Some(br) => br.forward(out),
            None => out,
        };
        (out, feat)
    }

    fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<Value, ModelError> {
        let x = self.projection_layer.onnx(b, x)?;
        let mut levels = Vec::with_capacity(5);
        for ((stage, (hs, ws)), s) in self
            .stages
            .iter()
            .zip(pyramid_sizes(x.h, x.w))
            .zip(PYRAMID_SCALES)
        {
            let y = if s > 1.0 {
                let up = b.resize_bilinear(&x, hs, ws);
                let y = b.conv(&up, stage)?;
                b.adaptive_avg_pool(&y, x.h, x.w)
            } else if s < 1.0 {
                let down = b.adaptive_avg_pool(&x, hs, ws);
                let y = b.conv(&down, stage)?;
                b.resize_bilinear(&y, x.h, x.w)
            } else {
                b.conv(&x, stage)?
            };
            levels.push(y);
        }
        let refs: Vec<&Value> = levels.iter().collect();
        let cat = b.concat(&refs);
        let cat = self.merge_br.onnx(b, &cat)?;
        let shuffled = b.gather_channels(&cat, &shuffle_order(cat.c, 5));
        let feat = self.merge_cbr.onnx(b, &shuffled)?;
        let out = b.conv(&feat, &self.merge_conv)?;
        match &self.br {
            Some(br) => br.onnx(b, &out),
            None => Ok(out),
        }
    }
}

/// Encoder features weighted by their global context (EdgeNets' `EfficientPWConv`).
#[derive(Module, Debug)]
pub struct PointwiseMerge {
    wt: Conv2d,
    expansion: Cbr,
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

impl PointwiseMerge {
    fn new(init: &Init, key: &str, nin: usize, nout: usize) -> Result<Self, ModelError> {
        Ok(Self {
            wt: conv(
                init,
                &format!("{key}.wt_layer.1"),
                ConvSpec::new(nin, nout, 1),
            )?,
            expansion: Cbr::new(
                init,
                &format!("{key}.expansion_layer"),
                Keys::Sequential,
                ConvSpec::new(nin, nout, 3).groups(gcd(nin, nout)),
                true,
                EPS,
            )?,
        })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let wt = burn::tensor::activation::sigmoid(
            self.wt
                .forward(burn::tensor::module::adaptive_avg_pool2d(x.clone(), [1, 1])),
        );
        self.expansion.forward(x) * wt
    }

    fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<Value, ModelError> {
        let g = b.global_avg_pool(x);
        let wt = b.conv(&g, &self.wt)?;
        let wt = b.sigmoid(&wt);
        let y = self.expansion.onnx(b, x)?;
        Ok(b.mul(&y, &wt))
    }
}

/// The outputs of a forward pass, each at the input size.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// Main logits `[N, classes, H, W]`.
    pub out: Tensor<4>,
    /// Auxiliary logits (MS2PL), `[N, classes, H, W]`.
    pub aux: Option<Tensor<4>>,
    /// The main decoder's last features (before its classifier), `[N, proj, H/2, W/2]`: the
    /// feature space of MS2PL's prototypes.
    pub feat: Tensor<4>,
}

/// ESPNetv2 segmentation network.
#[derive(Module, Debug)]
pub struct EspNetV2 {
    level1: Cbr,
    level2_0: DownSampler,
    level3_0: DownSampler,
    level3: Vec<Eesp>,
    level4_0: DownSampler,
    level4: Vec<Eesp>,
    bu_dec_l1: PyramidPool,
    merge_enc_dec_l2: PointwiseMerge,
    bu_br_l2: Br,
    bu_dec_l2: PyramidPool,
    merge_enc_dec_l3: PointwiseMerge,
    bu_br_l3: Br,
    bu_dec_l3: PyramidPool,
    merge_enc_dec_l4: PointwiseMerge,
    bu_br_l4: Br,
    bu_dec_l4: PyramidPool,
    aux_decoder: Option<PyramidPool>,
}

impl EspNetV2 {
    /// Builds the network, fresh or from `init.weights` by EdgeNets' key names.
    pub fn new(init: &Init, config: Config) -> Result<Self, ModelError> {
        let [c1, c2, c3, c4] = encoder_widths(config.scale).ok_or_else(|| {
            ModelError::Config(format!(
                "ESPNetv2 scale {} is not one of 0.5, 1.0, 1.25, 1.5, 2.0",
                config.scale
            ))
        })?;
        let classes = config.classes;
        let (proj, bias, aux) = match config.variant {
            Variant::EdgeNets => ((classes / 2).min(16), true, false),
            Variant::Ms2pl => (16, false, true),
        };
        let dec = [64, 48, 32, classes];
        let base = |k: &str| format!("base_net.{k}");
        let units = |key: &str, n: usize, c: usize, r: usize| -> Result<Vec<Eesp>, ModelError> {
            (0..n)
                .map(|i| Eesp::new(init, &format!("{key}.{i}"), c, c, 1, r))
                .collect()
        };
        Ok(Self {
            level1: Cbr::new(
                init,
                &base("level1"),
                Keys::Named,
                ConvSpec::new(3, c1, 3).stride(2),
                true,
                EPS,
            )?,
            level2_0: DownSampler::new(init, &base("level2_0"), c1, c2, R_LIM[0])?,
            level3_0: DownSampler::new(init, &base("level3_0"), c2, c3, R_LIM[1])?,
            level3: units(&base("level3"), 3, c3, R_LIM[2])?,
            level4_0: DownSampler::new(init, &base("level4_0"), c3, c4, R_LIM[3])?,
            level4: units(&base("level4"), 7, c4, R_LIM[4])?,
            bu_dec_l1: PyramidPool::new(init, "bu_dec_l1", c4, proj, dec[0], true, false)?,
            merge_enc_dec_l2: PointwiseMerge::new(init, "merge_enc_dec_l2", c3, dec[0])?,
            bu_br_l2: Br::new(init, "bu_br_l2.0", "bu_br_l2.1", dec[0], EPS)?,
            bu_dec_l2: PyramidPool::new(init, "bu_dec_l2", dec[0], proj, dec[1], true, false)?,
            merge_enc_dec_l3: PointwiseMerge::new(init, "merge_enc_dec_l3", c2, dec[1])?,
            bu_br_l3: Br::new(init, "bu_br_l3.0", "bu_br_l3.1", dec[1], EPS)?,
            bu_dec_l3: PyramidPool::new(init, "bu_dec_l3", dec[1], proj, dec[2], true, false)?,
            merge_enc_dec_l4: PointwiseMerge::new(init, "merge_enc_dec_l4", c1, dec[2])?,
            bu_br_l4: Br::new(init, "bu_br_l4.0", "bu_br_l4.1", dec[2], EPS)?,
            bu_dec_l4: PyramidPool::new(init, "bu_dec_l4", dec[2], proj, dec[3], false, bias)?,
            aux_decoder: if aux {
                Some(PyramidPool::new(
                    init,
                    "aux_decoder",
                    dec[2],
                    proj,
                    classes,
                    false,
                    false,
                )?)
            } else {
                None
            },
        })
    }

    /// The network on the CPU (`flex`) from a full `state_dict` held in memory, loaded
    /// strictly; `label` names it in errors.
    pub fn from_state_dict(
        config: Config,
        tensors: crate::fresh::Tensors,
        label: &str,
    ) -> Result<Self, ModelError> {
        let weights = crate::weights::Weights::from_tensors(std::path::Path::new(label), tensors);
        let model = Self::new(&Init::new(Device::flex(), Some(&weights)), config)?;
        weights.check_all_taken()?;
        Ok(model)
    }

    /// Forward pass on `[N, 3, H, W]` (H and W multiples of 32).
    pub fn forward(&self, x: Tensor<4>) -> Outputs {
        let [_, _, h, w] = x.dims();
        let l1 = self.level1.forward(x.clone());
        let l2 = self.level2_0.forward(l1.clone(), &x);
        let mut l3 = self.level3_0.forward(l2.clone(), &x);
        for u in &self.level3 {
            l3 = u.forward(l3);
        }
        let mut l4 = self.level4_0.forward(l3.clone(), &x);
        for u in &self.level4 {
            l4 = u.forward(l4);
        }
        let up2 = |t: Tensor<4>| {
            let [_, _, th, tw] = t.dims();
            resize_bilinear(t, 2 * th, 2 * tw)
        };
        let (d, _) = self.bu_dec_l1.forward(l4);
        let d = self
            .bu_br_l2
            .forward(up2(d) + self.merge_enc_dec_l2.forward(l3));
        let (d, _) = self.bu_dec_l2.forward(d);
        let d = self
            .bu_br_l3
            .forward(up2(d) + self.merge_enc_dec_l3.forward(l2));
        let (d3, _) = self.bu_dec_l3.forward(d);
        let aux = self
            .aux_decoder
            .as_ref()
            .map(|a| resize_bilinear(a.forward(d3.clone()).0, h, w));
        let d = self
            .bu_br_l4
            .forward(up2(d3) + self.merge_enc_dec_l4.forward(l1));
        let (out, feat) = self.bu_dec_l4.forward(d);
        Outputs {
            out: resize_bilinear(out, h, w),
            aux,
            feat,
        }
    }

    /// Writes the ONNX graph: input `input`, outputs `logits` (and `aux`).
    pub fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<(), ModelError> {
        let l1 = self.level1.onnx(b, x)?;
        let l2 = self.level2_0.onnx(b, &l1, x)?;
        let mut l3 = self.level3_0.onnx(b, &l2, x)?;
        for u in &self.level3 {
            l3 = u.onnx(b, &l3)?;
        }
        let mut l4 = self.level4_0.onnx(b, &l3, x)?;
        for u in &self.level4 {
            l4 = u.onnx(b, &l4)?;
        }
        let up2 = |b: &mut OnnxBuilder, t: &Value| b.resize_bilinear(t, 2 * t.h, 2 * t.w);
        let d = self.bu_dec_l1.onnx(b, &l4)?;
        let d = up2(b, &d);
        let m = self.merge_enc_dec_l2.onnx(b, &l3)?;
        let d = b.add(&d, &m);
        let d = self.bu_br_l2.onnx(b, &d)?;
        let d = self.bu_dec_l2.onnx(b, &d)?;
        let d = up2(b, &d);
        let m = self.merge_enc_dec_l3.onnx(b, &l2)?;
        let d = b.add(&d, &m);
        let d = self.bu_br_l3.onnx(b, &d)?;
        let d3 = self.bu_dec_l3.onnx(b, &d)?;
        let d = up2(b, &d3);
        let m = self.merge_enc_dec_l4.onnx(b, &l1)?;
        let d = b.add(&d, &m);
        let d = self.bu_br_l4.onnx(b, &d)?;
        let out = self.bu_dec_l4.onnx(b, &d)?;
        let out = b.resize_bilinear(&out, x.h, x.w);
        b.output(&out, "logits");
        if let Some(a) = &self.aux_decoder {
            let aux = a.onnx(b, &d3)?;
            let aux = b.resize_bilinear(&aux, x.h, x.w);
            b.output(&aux, "aux");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilations_match_the_architecture_table() {
        assert_eq!(eesp_dilations(13), [1, 2, 3, 4]);
        assert_eq!(eesp_dilations(9), [1, 2, 3, 4]);
        assert_eq!(eesp_dilations(7), [1, 1, 2, 3]);
    }

    #[test]
    fn pyramid_sizes_use_python_float_ceil() {
        // bu_dec_l1 at 16x32 (city); bu_dec_l3 at 64x120 (MS2PL), where float64 120 * 0.1
        // rounds to exactly 12, so the level is 7x12 as in the architecture description.
        assert_eq!(
            pyramid_sizes(16, 32),
            [(32, 64), (24, 48), (16, 32), (8, 16), (5, 5)]
        );
        assert_eq!(pyramid_sizes(64, 120)[4], (7, 12));
        assert_eq!(pyramid_sizes(128, 256)[4], (13, 26));
        assert_eq!(pyramid_sizes(32, 64)[4], (5, 7));
    }

    #[test]
    fn shuffle_interleaves_the_scales() {
        // 5 scales x 2 channels: new j*5+i = old i*2+j.
        assert_eq!(shuffle_order(10, 5), vec![0, 2, 4, 6, 8, 1, 3, 5, 7, 9]);
    }
}
