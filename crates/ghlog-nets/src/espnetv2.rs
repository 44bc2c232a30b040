//! ESPNetv2 for semantic segmentation (Mehta et al., CVPR 2019), as in sacmehta/EdgeNets
//! `ESPNetv2Segmentation`, and the MS2PL variant with an auxiliary decoder (the paper's
//! appendix A; ShigemichiMatsuzaki/EdgeNets): EESP units with their dilation rates, strided EESP
//! with input reinforcement, efficient pyramid pooling, the bottom-up decoder. Written once over
//! [`Ops`], under EdgeNets' key names.

use crate::ops::{br, cbr, ConvSpec, Keys, Ops};
use crate::{ModelError, Outputs};

const EPS: f64 = 1e-5;
/// Pyramid scales of `EfficientPyrPool`, in channel-concatenation order.
const PYRAMID_SCALES: [f64; 5] = [2.0, 1.5, 1.0, 0.5, 0.1];
/// Kernel-size limits of the strided units (level2_0, level3_0, level4_0) and of the
/// stride-1 units of level 3 and 4.
const R_LIM: [usize; 5] = [13, 11, 9, 9, 7];
/// The input's width and height must be multiples of this.
pub const MULTIPLE: usize = 32;

/// Encoder widths `[level1, level2, level3, level4]` by network scale (EdgeNets'
/// `espnetv2_config`).
const WIDTHS: [(f32, [usize; 4]); 5] = [
    (0.5, [16, 32, 64, 128]),
    (1.0, [32, 64, 128, 256]),
    (1.25, [32, 80, 160, 320]),
    (1.5, [32, 96, 192, 384]),
    (2.0, [32, 128, 256, 512]),
];

/// The network scales there are.
pub const SCALES: [f32; 5] = [
    WIDTHS[0].0,
    WIDTHS[1].0,
    WIDTHS[2].0,
    WIDTHS[3].0,
    WIDTHS[4].0,
];

/// Encoder widths `[level1, level2, level3, level4]` for a network scale `s`.
pub fn encoder_widths(s: f32) -> Option<[usize; 4]> {
    WIDTHS
        .iter()
        .find(|(k, _)| (k - s).abs() < 1e-6)
        .map(|(_, w)| *w)
}

/// Which code base's decoder layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Variant {
    /// sacmehta/EdgeNets: pyramid projection `min(classes / 2, 16)`, a bias on the last 1x1
    /// convolution, no auxiliary decoder.
    EdgeNets,
    /// MS2PL's fork: projection 16, no biases, an auxiliary decoder on the 1/4-scale features.
    Ms2pl,
}

/// The network's configuration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Config {
    /// Network scale (0.5, 1.0, 1.25, 1.5, 2.0).
    pub scale: f32,
    /// Output classes.
    pub classes: usize,
    /// Decoder layout.
    pub variant: Variant,
}

impl Config {
    /// MS2PL's layout when `aux`, else EdgeNets'.
    pub fn new(scale: f32, aux: bool, classes: usize) -> Self {
        Self {
            scale,
            classes,
            variant: if aux {
                Variant::Ms2pl
            } else {
                Variant::EdgeNets
            },
        }
    }

    /// The encoder widths, or why the scale has none.
    pub fn widths(&self) -> Result<[usize; 4], ModelError> {
        encoder_widths(self.scale).ok_or(ModelError::Scale(self.scale))
    }
}

/// Dilations of the four EESP branches: kernel sizes 3, 5, 7, 9, those above `r_lim` set to 3,
/// sorted, `d = (k - 1) / 2`.
pub fn eesp_dilations(r_lim: usize) -> [usize; 4] {
    let mut k = [3, 5, 7, 9].map(|k| if k <= r_lim { k } else { 3 });
    k.sort_unstable();
    k.map(|k| (k - 1) / 2)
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

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Extremely efficient spatial pyramid unit. Strided units have a `module_act` too, which is
/// never called (the checkpoints hold it): [`crate::shapes::Shapes`] lists it from
/// [`unused_prelu`].
fn eesp<O: Ops>(
    o: &mut O,
    key: &str,
    x: &O::T,
    nout: usize,
    stride: usize,
    r_lim: usize,
) -> Result<O::T, ModelError> {
    let [nin, _, _] = o.shape(x);
    let n = nout / 4;
    let p = cbr(
        o,
        &format!("{key}.proj_1x1"),
        Keys::Named,
        x,
        ConvSpec::new(nin, n, 1).groups(4),
        true,
        EPS,
    )?;
    let mut outs: Vec<O::T> = Vec::with_capacity(4);
    for (i, d) in eesp_dilations(r_lim).into_iter().enumerate() {
        let spec = ConvSpec::new(n, n, 3).stride(stride).dilation(d).groups(n);
        let y = o.conv(&format!("{key}.spp_dw.{i}.conv"), &p, spec)?;
        let y = match outs.last() {
            Some(prev) => o.add(&y, prev),
            None => y,
        };
        outs.push(y);
    }
    let refs: Vec<&O::T> = outs.iter().collect();
    let cat = o.concat(&refs);
    let cat = br(
        o,
        &format!("{key}.br_after_cat.bn"),
        &format!("{key}.br_after_cat.act"),
        &cat,
        EPS,
    )?;
    let e = cbr(
        o,
        &format!("{key}.conv_1x1_exp"),
        Keys::Named,
        &cat,
        ConvSpec::new(nout, nout, 1).groups(4),
        false,
        EPS,
    )?;
    if stride == 2 {
        return Ok(e);
    }
    let s = o.add(&e, x);
    o.prelu(&format!("{key}.module_act"), &s)
}

/// The keys of the strided EESP units' `module_act`, which the checkpoints hold and the forward
/// pass never reads, with their widths.
pub fn unused_prelu(config: &Config) -> Result<Vec<(String, usize)>, ModelError> {
    let [c1, c2, c3, c4] = config.widths()?;
    Ok([
        ("level2_0", c1, c2),
        ("level3_0", c2, c3),
        ("level4_0", c3, c4),
    ]
    .into_iter()
    .map(|(k, nin, nout)| (format!("base_net.{k}.eesp.module_act"), nout - nin))
    .collect())
}

/// Strided EESP beside an average pool, with input reinforcement from the image.
fn down<O: Ops>(
    o: &mut O,
    key: &str,
    x: &O::T,
    image: &O::T,
    nout: usize,
    r_lim: usize,
) -> Result<O::T, ModelError> {
    let [nin, _, _] = o.shape(x);
    let avg = o.avg_pool_3x3s2(x);
    let e = eesp(o, &format!("{key}.eesp"), x, nout - nin, 2, r_lim)?;
    let h = o.shape(&avg)[1];
    let out = o.concat(&[&avg, &e]);
    let mut pooled: Option<O::T> = None;
    loop {
        let src = pooled.as_ref().unwrap_or(image);
        if o.shape(src)[1] <= h {
            break;
        }
        pooled = Some(o.avg_pool_3x3s2(src));
    }
    let reinf = pooled.as_ref().unwrap_or(image);
    let reinf = cbr(
        o,
        &format!("{key}.inp_reinf.0"),
        Keys::Named,
        reinf,
        ConvSpec::new(3, 3, 3),
        true,
        EPS,
    )?;
    let reinf = cbr(
        o,
        &format!("{key}.inp_reinf.1"),
        Keys::Named,
        &reinf,
        ConvSpec::new(3, nout, 1),
        false,
        EPS,
    )?;
    let s = o.add(&out, &reinf);
    o.prelu(&format!("{key}.act"), &s)
}

/// Efficient pyramid pooling to `nout` channels through `proj`: the output and the
/// `proj`-channel features before the last 1x1 convolution (what MS2PL's hooks capture as
/// `main_feat` / `aux_feat`).
#[allow(clippy::too_many_arguments)]
fn pyramid<O: Ops>(
    o: &mut O,
    key: &str,
    x: &O::T,
    proj: usize,
    nout: usize,
    last_br: bool,
    last_bias: bool,
) -> Result<(O::T, O::T), ModelError> {
    let [nin, _, _] = o.shape(x);
    let x = cbr(
        o,
        &format!("{key}.projection_layer"),
        Keys::Sequential,
        x,
        ConvSpec::new(nin, proj, 1),
        true,
        EPS,
    )?;
    let [_, h, w] = o.shape(&x);
    let mut levels = Vec::with_capacity(5);
    for (i, ((hs, ws), s)) in pyramid_sizes(h, w)
        .into_iter()
        .zip(PYRAMID_SCALES)
        .enumerate()
    {
        let stage = format!("{key}.stages.{i}");
        let spec = ConvSpec::new(proj, proj, 3).groups(proj);
        let y = if s > 1.0 {
            let up = o.resize_bilinear(&x, hs, ws);
            let y = o.conv(&stage, &up, spec)?;
            o.adaptive_avg_pool(&y, h, w)
        } else if s < 1.0 {
            let pooled = o.adaptive_avg_pool(&x, hs, ws);
            let y = o.conv(&stage, &pooled, spec)?;
            o.resize_bilinear(&y, h, w)
        } else {
            o.conv(&stage, &x, spec)?
        };
        levels.push(y);
    }
    let refs: Vec<&O::T> = levels.iter().collect();
    let cat = o.concat(&refs);
    let cat = br(
        o,
        &format!("{key}.merge_layer.0.br.0"),
        &format!("{key}.merge_layer.0.br.1"),
        &cat,
        EPS,
    )?;
    let shuffled = o.gather_channels(&cat, &shuffle_order(5 * proj, 5));
    let feat = cbr(
        o,
        &format!("{key}.merge_layer.2"),
        Keys::Sequential,
        &shuffled,
        ConvSpec::new(5 * proj, proj, 3).groups(proj),
        true,
        EPS,
    )?;
    let out = o.conv(
        &format!("{key}.merge_layer.3"),
        &feat,
        ConvSpec::new(proj, nout, 1).bias(last_bias),
    )?;
    let out = if last_br {
        br(
            o,
            &format!("{key}.br.br.0"),
            &format!("{key}.br.br.1"),
            &out,
            EPS,
        )?
    } else {
        out
    };
    Ok((out, feat))
}

/// Encoder features weighted by their global context (EdgeNets' `EfficientPWConv`).
fn merge<O: Ops>(o: &mut O, key: &str, x: &O::T, nout: usize) -> Result<O::T, ModelError> {
    let [nin, _, _] = o.shape(x);
    let g = o.adaptive_avg_pool(x, 1, 1);
    let wt = o.conv(
        &format!("{key}.wt_layer.1"),
        &g,
        ConvSpec::new(nin, nout, 1),
    )?;
    let wt = o.sigmoid(&wt);
    let y = cbr(
        o,
        &format!("{key}.expansion_layer"),
        Keys::Sequential,
        x,
        ConvSpec::new(nin, nout, 3).groups(gcd(nin, nout)),
        true,
        EPS,
    )?;
    Ok(o.mul(&y, &wt))
}

/// The forward pass on `x` `[N, 3, H, W]` (H and W multiples of 32): the logits, MS2PL's
/// auxiliary logits, and the main decoder's last features (before its classifier,
/// `[N, proj, H/2, W/2]`: the feature space of MS2PL's prototypes).
pub fn forward<O: Ops>(o: &mut O, config: &Config, x: &O::T) -> Result<Outputs<O::T>, ModelError> {
    let [c1, c2, c3, c4] = config.widths()?;
    let classes = config.classes;
    let (proj, bias, aux) = match config.variant {
        Variant::EdgeNets => ((classes / 2).min(16), true, false),
        Variant::Ms2pl => (16, false, true),
    };
    let [_, h, w] = o.shape(x);
    let l1 = cbr(
        o,
        "base_net.level1",
        Keys::Named,
        x,
        ConvSpec::new(3, c1, 3).stride(2),
        true,
        EPS,
    )?;
    let l2 = down(o, "base_net.level2_0", &l1, x, c2, R_LIM[0])?;
    let mut l3 = down(o, "base_net.level3_0", &l2, x, c3, R_LIM[1])?;
    for i in 0..3 {
        l3 = eesp(o, &format!("base_net.level3.{i}"), &l3, c3, 1, R_LIM[2])?;
    }
    let mut l4 = down(o, "base_net.level4_0", &l3, x, c4, R_LIM[3])?;
    for i in 0..7 {
        l4 = eesp(o, &format!("base_net.level4.{i}"), &l4, c4, 1, R_LIM[4])?;
    }
    let up2 = |o: &mut O, t: &O::T| {
        let [_, th, tw] = o.shape(t);
        o.resize_bilinear(t, 2 * th, 2 * tw)
    };
    let dec = [64, 48, 32, classes];
    let mut d = l4;
    for (level, skip, nout) in [(1, &l3, dec[0]), (2, &l2, dec[1])] {
        let (p, _) = pyramid(o, &format!("bu_dec_l{level}"), &d, proj, nout, true, false)?;
        let up = up2(o, &p);
        let m = merge(o, &format!("merge_enc_dec_l{}", level + 1), skip, nout)?;
        let s = o.add(&up, &m);
        let n = level + 1;
        d = br(
            o,
            &format!("bu_br_l{n}.0"),
            &format!("bu_br_l{n}.1"),
            &s,
            EPS,
        )?;
    }
    let (d3, _) = pyramid(o, "bu_dec_l3", &d, proj, dec[2], true, false)?;
    let aux = if aux {
        let (a, _) = pyramid(o, "aux_decoder", &d3, proj, classes, false, false)?;
        Some(o.resize_bilinear(&a, h, w))
    } else {
        None
    };
    let up = up2(o, &d3);
    let m = merge(o, "merge_enc_dec_l4", &l1, dec[2])?;
    let s = o.add(&up, &m);
    let d = br(o, "bu_br_l4.0", "bu_br_l4.1", &s, EPS)?;
    let (out, feat) = pyramid(o, "bu_dec_l4", &d, proj, dec[3], false, bias)?;
    Ok(Outputs {
        out: o.resize_bilinear(&out, h, w),
        aux,
        feat: Some(feat),
    })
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
