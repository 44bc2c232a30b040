//! ESPNet (v1, Mehta et al., ECCV 2018) as in sacmehta/ESPNet `train/Model.py` `ESPNet(classes,
//! p, q)`: the encoder with efficient spatial pyramid blocks and input injection, and the
//! decoder with 2x2 transposed convolutions up to the full input resolution. Written once over
//! [`Ops`], under `train/Model.py`'s key names.

use crate::ops::{br, cbr, ConvSpec, Keys, Ops};
use crate::ModelError;

const EPS: f64 = 1e-3;
const DILATIONS: [usize; 5] = [1, 2, 4, 8, 16];
/// The input's width and height must be multiples of this.
pub const MULTIPLE: usize = 8;

/// The network's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Config {
    /// Output classes.
    pub classes: usize,
    /// Blocks at level 2.
    pub p: usize,
    /// Blocks at level 3.
    pub q: usize,
}

/// An ESP block to `nout` channels: the strided first block of a level (`DownSamplerB`) when
/// `down`, a residual one (`DilatedParllelResidualBlockB`) when `residual`.
fn esp_block<O: Ops>(
    o: &mut O,
    key: &str,
    x: &O::T,
    nout: usize,
    down: bool,
    residual: bool,
) -> Result<O::T, ModelError> {
    let [nin, _, _] = o.shape(x);
    let n = nout / 5;
    let n1 = nout - 4 * n;
    let c1 = if down {
        ConvSpec::new(nin, n, 3).stride(2)
    } else {
        ConvSpec::new(nin, n, 1)
    };
    let c = o.conv(&format!("{key}.c1.conv"), x, c1)?;
    let mut outs: Vec<O::T> = Vec::with_capacity(5);
    for (i, d) in DILATIONS.into_iter().enumerate() {
        let out = if i == 0 { n1 } else { n };
        let y = o.conv(
            &format!("{key}.d{d}.conv"),
            &c,
            ConvSpec::new(n, out, 3).dilation(d),
        )?;
        // d1 stands alone; d2 starts the running sum that d4, d8, d16 add to.
        let y = match (i, outs.last()) {
            (2.., Some(prev)) => o.add(&y, prev),
            _ => y,
        };
        outs.push(y);
    }
    let refs: Vec<&O::T> = outs.iter().collect();
    let mut cat = o.concat(&refs);
    if residual {
        cat = o.add(&cat, x);
    }
    // DownSamplerB names its BN and PReLU `.bn` / `.act`; the residual block wraps them in a
    // BR module `.bn.bn` / `.bn.act`.
    let (bn, act) = if down {
        (format!("{key}.bn"), format!("{key}.act"))
    } else {
        (format!("{key}.bn.bn"), format!("{key}.bn.act"))
    };
    br(o, &bn, &act, &cat, EPS)
}

/// `BR` under `key.bn` / `key.act`.
fn br_named<O: Ops>(o: &mut O, key: &str, x: &O::T) -> Result<O::T, ModelError> {
    br(o, &format!("{key}.bn"), &format!("{key}.act"), x, EPS)
}

/// The forward pass on `x` `[N, 3, H, W]` (H and W multiples of 8): the logits.
pub fn forward<O: Ops>(o: &mut O, config: &Config, x: &O::T) -> Result<O::T, ModelError> {
    let c = config.classes;
    // The decoder's ESP block splits the classes over its five branches.
    if c < 5 {
        return Err(ModelError::TooFewClasses {
            arch: "ESPNet",
            min: 5,
        });
    }
    let output0 = cbr(
        o,
        "encoder.level1",
        Keys::Named,
        x,
        ConvSpec::new(3, 16, 3).stride(2),
        true,
        EPS,
    )?;
    let inp1 = o.avg_pool_3x3s2(x);
    let inp2 = o.avg_pool_3x3s2(&inp1);
    let cat = o.concat(&[&output0, &inp1]);
    let output0_cat = br_named(o, "encoder.b1", &cat)?;
    let output1_0 = esp_block(o, "encoder.level2_0", &output0_cat, 64, true, false)?;
    let mut output1 = None;
    for i in 0..config.p {
        let prev = output1.as_ref().unwrap_or(&output1_0);
        output1 = Some(esp_block(
            o,
            &format!("encoder.level2.{i}"),
            prev,
            64,
            false,
            true,
        )?);
    }
    let cat = o.concat(&[output1.as_ref().unwrap_or(&output1_0), &output1_0, &inp2]);
    let output1_cat = br_named(o, "encoder.b2", &cat)?;
    let output2_0 = esp_block(o, "encoder.level3_0", &output1_cat, 128, true, false)?;
    let mut output2 = None;
    for i in 0..config.q {
        let prev = output2.as_ref().unwrap_or(&output2_0);
        output2 = Some(esp_block(
            o,
            &format!("encoder.level3.{i}"),
            prev,
            128,
            false,
            true,
        )?);
    }
    let cat = o.concat(&[&output2_0, output2.as_ref().unwrap_or(&output2_0)]);
    let output2_cat = br_named(o, "encoder.b3", &cat)?;
    let enc = o.conv(
        "encoder.classifier.conv",
        &output2_cat,
        ConvSpec::new(256, c, 1),
    )?;
    let enc = o.batch_norm("br", &enc, EPS)?;
    let output2_c = o.conv_transpose_2x2("up_l3.0", &enc, c)?;
    let output1_c = o.conv("level3_C.conv", &output1_cat, ConvSpec::new(128 + 3, c, 1))?;
    let cat = o.concat(&[&output1_c, &output2_c]);
    let comb = br_named(o, "combine_l2_l3.0", &cat)?;
    let comb = esp_block(o, "combine_l2_l3.1", &comb, c, false, false)?;
    let comb = o.conv_transpose_2x2("up_l2.0", &comb, c)?;
    let comb = br_named(o, "up_l2.1", &comb)?;
    let cat = o.concat(&[&comb, &output0_cat]);
    let f = cbr(
        o,
        "conv",
        Keys::Named,
        &cat,
        ConvSpec::new(16 + 3 + c, c, 3),
        true,
        EPS,
    )?;
    o.conv_transpose_2x2("classifier", &f, c)
}
