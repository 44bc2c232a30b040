//! ESPNet (v1, Mehta et al., ECCV 2018) as in sacmehta/ESPNet `train/Model.py` `ESPNet(classes,
//! p, q)`: the encoder with efficient spatial pyramid blocks and input injection, and the
//! decoder with 2x2 transposed convolutions up to the full input resolution.

use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::{BatchNorm, PRelu};
use burn::prelude::*;

use crate::export::{OnnxBuilder, Value};
use crate::layers::{
    avg_pool_3x3s2, batch_norm, conv, conv_transpose_2x2, prelu, Br, Cbr, ConvSpec, Init, Keys,
};
use crate::ModelError;

const EPS: f64 = 1e-3;
const DILATIONS: [usize; 5] = [1, 2, 4, 8, 16];

/// The network's configuration.
#[derive(Debug, Clone, Copy)]
pub struct Config {
    /// Output classes.
    pub classes: usize,
    /// Blocks at level 2.
    pub p: usize,
    /// Blocks at level 3.
    pub q: usize,
}

/// Five dilated branches with hierarchical feature fusion: `DownSamplerB` (strided 3x3
/// reduction, no residual) or `DilatedParllelResidualBlockB` (1x1 reduction, optional
/// residual).
#[derive(Module, Debug)]
pub struct EspBlock {
    c1: Conv2d,
    branches: Vec<Conv2d>,
    bn: BatchNorm,
    act: PRelu,
    #[module(skip)]
    residual: bool,
}

impl EspBlock {
    fn new(
        init: &Init,
        key: &str,
        nin: usize,
        nout: usize,
        down: bool,
        residual: bool,
    ) -> Result<Self, ModelError> {
        let n = nout / 5;
        let n1 = nout - 4 * n;
        let c1 = if down {
            conv(
                init,
                &format!("{key}.c1.conv"),
                ConvSpec::new(nin, n, 3).stride(2),
            )?
        } else {
            conv(init, &format!("{key}.c1.conv"), ConvSpec::new(nin, n, 1))?
        };
        let branches = DILATIONS
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let out = if i == 0 { n1 } else { n };
                conv(
                    init,
                    &format!("{key}.d{d}.conv"),
                    ConvSpec::new(n, out, 3).dilation(d),
                )
            })
            .collect::<Result<_, _>>()?;
        // DownSamplerB names its BN and PReLU `.bn` / `.act`; the residual block wraps them in
        // a BR module `.bn.bn` / `.bn.act`.
        let (bn_key, act_key) = if down {
            (format!("{key}.bn"), format!("{key}.act"))
        } else {
            (format!("{key}.bn.bn"), format!("{key}.bn.act"))
        };
        Ok(Self {
            c1,
            branches,
            bn: batch_norm(init, &bn_key, nout, EPS)?,
            act: prelu(init, &act_key, nout)?,
            residual,
        })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let o = self.c1.forward(x.clone());
        let mut outs: Vec<Tensor<4>> = Vec::with_capacity(5);
        for (i, b) in self.branches.iter().enumerate() {
            let y = b.forward(o.clone());
            // d1 stands alone; d2 starts the running sum that d4, d8, d16 add to.
            let y = match (i, outs.last()) {
                (2.., Some(prev)) => y + prev.clone(),
                _ => y,
            };
            outs.push(y);
        }
        let mut cat = Tensor::cat(outs, 1);
        if self.residual {
            cat = cat + x;
        }
        self.act.forward(self.bn.forward(cat))
    }

    fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<Value, ModelError> {
        let o = b.conv(x, &self.c1)?;
        let mut outs: Vec<Value> = Vec::with_capacity(5);
        for (i, c) in self.branches.iter().enumerate() {
            let y = b.conv(&o, c)?;
            let y = match (i, outs.last()) {
                (2.., Some(prev)) => b.add(&y, prev),
                _ => y,
            };
            outs.push(y);
        }
        let refs: Vec<&Value> = outs.iter().collect();
        let mut cat = b.concat(&refs);
        if self.residual {
            cat = b.add(&cat, x);
        }
        let y = b.batch_norm(&cat, &self.bn)?;
        b.prelu(&y, &self.act)
    }
}

/// ESPNet with its decoder.
#[derive(Module, Debug)]
pub struct EspNet {
    level1: Cbr,
    b1: Br,
    level2_0: EspBlock,
    level2: Vec<EspBlock>,
    b2: Br,
    level3_0: EspBlock,
    level3: Vec<EspBlock>,
    b3: Br,
    classifier_enc: Conv2d,
    level3_c: Conv2d,
    br: BatchNorm,
    up_l3: ConvTranspose2d,
    combine_br: Br,
    combine: EspBlock,
    up_l2: ConvTranspose2d,
    up_l2_br: Br,
    conv: Cbr,
    classifier: ConvTranspose2d,
}

impl EspNet {
    /// Builds the network, fresh or from `init.weights` by ESPNet's key names.
    pub fn new(init: &Init, config: Config) -> Result<Self, ModelError> {
        let c = config.classes;
        let e = |k: &str| format!("encoder.{k}");
        let br =
            |k: &str, ch: usize| Br::new(init, &format!("{k}.bn"), &format!("{k}.act"), ch, EPS);
        Ok(Self {
            level1: Cbr::new(
                init,
                &e("level1"),
                Keys::Named,
                ConvSpec::new(3, 16, 3).stride(2),
                true,
                EPS,
            )?,
            b1: br(&e("b1"), 16 + 3)?,
            level2_0: EspBlock::new(init, &e("level2_0"), 16 + 3, 64, true, false)?,
            level2: (0..config.p)
                .map(|i| EspBlock::new(init, &e(&format!("level2.{i}")), 64, 64, false, true))
                .collect::<Result<_, _>>()?,
            b2: br(&e("b2"), 128 + 3)?,
            level3_0: EspBlock::new(init, &e("level3_0"), 128 + 3, 128, true, false)?,
            level3: (0..config.q)
                .map(|i| EspBlock::new(init, &e(&format!("level3.{i}")), 128, 128, false, true))
                .collect::<Result<_, _>>()?,
            b3: br(&e("b3"), 256)?,
            classifier_enc: conv(init, &e("classifier.conv"), ConvSpec::new(256, c, 1))?,
            level3_c: conv(init, "level3_C.conv", ConvSpec::new(128 + 3, c, 1))?,
            br: batch_norm(init, "br", c, EPS)?,
            up_l3: conv_transpose_2x2(init, "up_l3.0", c, c)?,
            combine_br: br("combine_l2_l3.0", 2 * c)?,
            combine: EspBlock::new(init, "combine_l2_l3.1", 2 * c, c, false, false)?,
            up_l2: conv_transpose_2x2(init, "up_l2.0", c, c)?,
            up_l2_br: br("up_l2.1", c)?,
            conv: Cbr::new(
                init,
                "conv",
                Keys::Named,
                ConvSpec::new(16 + 3 + c, c, 3),
                true,
                EPS,
            )?,
            classifier: conv_transpose_2x2(init, "classifier", c, c)?,
        })
    }

    /// Forward pass on `[N, 3, H, W]` (H and W multiples of 8): logits at the input size.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let output0 = self.level1.forward(x.clone());
        let inp1 = avg_pool_3x3s2(x);
        let inp2 = avg_pool_3x3s2(inp1.clone());
        let output0_cat = self.b1.forward(Tensor::cat(vec![output0, inp1], 1));
        let output1_0 = self.level2_0.forward(output0_cat.clone());
        let mut output1 = output1_0.clone();
        for b in &self.level2 {
            output1 = b.forward(output1);
        }
        let output1_cat = self
            .b2
            .forward(Tensor::cat(vec![output1, output1_0, inp2], 1));
        let output2_0 = self.level3_0.forward(output1_cat.clone());
        let mut output2 = output2_0.clone();
        for b in &self.level3 {
            output2 = b.forward(output2);
        }
        let output2_cat = self.b3.forward(Tensor::cat(vec![output2_0, output2], 1));
        let enc = self.classifier_enc.forward(output2_cat);
        let output2_c = self.up_l3.forward(self.br.forward(enc));
        let output1_c = self.level3_c.forward(output1_cat);
        let comb = self.combine.forward(
            self.combine_br
                .forward(Tensor::cat(vec![output1_c, output2_c], 1)),
        );
        let comb = self.up_l2_br.forward(self.up_l2.forward(comb));
        let f = self.conv.forward(Tensor::cat(vec![comb, output0_cat], 1));
        self.classifier.forward(f)
    }

    /// Writes the ONNX graph: input `input`, output `logits`.
    pub fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<(), ModelError> {
        let output0 = self.level1.onnx(b, x)?;
        let inp1 = b.avg_pool_3x3s2(x);
        let inp2 = b.avg_pool_3x3s2(&inp1);
        let cat = b.concat(&[&output0, &inp1]);
        let output0_cat = self.b1.onnx(b, &cat)?;
        let output1_0 = self.level2_0.onnx(b, &output0_cat)?;
        let mut output1 = output1_0.clone();
        for blk in &self.level2 {
            output1 = blk.onnx(b, &output1)?;
        }
        let cat = b.concat(&[&output1, &output1_0, &inp2]);
        let output1_cat = self.b2.onnx(b, &cat)?;
        let output2_0 = self.level3_0.onnx(b, &output1_cat)?;
        let mut output2 = output2_0.clone();
        for blk in &self.level3 {
            output2 = blk.onnx(b, &output2)?;
        }
        let cat = b.concat(&[&output2_0, &output2]);
        let output2_cat = self.b3.onnx(b, &cat)?;
        let enc = b.conv(&output2_cat, &self.classifier_enc)?;
        let enc = b.batch_norm(&enc, &self.br)?;
        let output2_c = b.conv_transpose(&enc, &self.up_l3)?;
        let output1_c = b.conv(&output1_cat, &self.level3_c)?;
        let cat = b.concat(&[&output1_c, &output2_c]);
        let comb = self.combine_br.onnx(b, &cat)?;
        let comb = self.combine.onnx(b, &comb)?;
        let comb = b.conv_transpose(&comb, &self.up_l2)?;
        let comb = self.up_l2_br.onnx(b, &comb)?;
        let cat = b.concat(&[&comb, &output0_cat]);
        let f = self.conv.onnx(b, &cat)?;
        let logits = b.conv_transpose(&f, &self.classifier)?;
        b.output(&logits, "logits");
        Ok(())
    }
}
