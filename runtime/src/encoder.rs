//! The vision encoder: normalise (+ resize, [`crate::resize`]) + centre crop → ResNet trunk
//! ([`Backbone`]: ResNet18/34 BasicBlocks or ResNet50/101/152 Bottlenecks; GroupNorm, or
//! BatchNorm folded at conversion) → SpatialSoftmax (1×1 conv to K maps, softmax over
//! positions, expected (x, y) against the numpy-linspace position grid, interleaved) →
//! Linear(2K, 2K) → ReLU.
#![forbid(unsafe_code)]

use crate::arena::Plan;
use crate::config::{
    backbone_groups, Backbone, BackboneNorm, ModelConfig, Norm, IMAGE_CHANNELS, LAYER_CHANNELS,
    MAX_BLOCKS, MAX_RESIZE_TAPS, STEM_PAD,
};
use crate::error::Error;
use crate::kernels::{conv2d, exp_shift_sum, group_norm, linear, max_pool2d_3x3s2p1, relu_inplace};
use crate::kernels::{conv2d_padded, conv2d_prepadded, conv3x3_winograd};
use crate::layout::{padded_len, Conv2dShape, WINOGRAD_POINTS};
use crate::normalize::normalize;
use crate::resize::{apply, taps};
use crate::tname;
use crate::weights::{TensorSource, Weights};

/// GroupNorm/BatchNorm eps in the trunk.
const NORM_EPS: f32 = 1e-5;

/// A trunk conv's normalisation.
#[derive(Clone, Copy, Debug)]
pub enum ConvNormParams<'a> {
    /// BatchNorm folded into the conv: its bias.
    Bias(&'a [f32]),
    /// GroupNorm(C/16, C) after the conv: (γ, β).
    GroupNorm(&'a [f32], &'a [f32]),
}

/// A trunk conv with its normalisation: conv (no bias) + GroupNorm, or a BatchNorm-folded conv
/// with bias. Kept small (80 bytes on 64-bit targets): an [`Encoder`] holds one per conv of up
/// to [`MAX_BLOCKS`] blocks.
#[derive(Clone, Copy, Debug)]
pub struct ConvNorm<'a> {
    /// (cout, cin, k, k), or the (36·cout, cin) Winograd weight of a 3×3 stride-1 conv.
    pub w: Weights<'a>,
    /// The normalisation.
    pub norm: ConvNormParams<'a>,
    /// Input channels.
    pub cin: u16,
    /// Output channels.
    pub cout: u16,
    /// Square kernel side.
    pub k: u8,
    /// Stride.
    pub stride: u8,
    /// Zero padding on each side.
    pub pad: u8,
    /// `w` is a Winograd weight.
    pub winograd: bool,
}

impl<'a> ConvNorm<'a> {
    /// An unused slot of [`Encoder`]'s fixed block array.
    const EMPTY: ConvNorm<'static> = ConvNorm {
        w: Weights::F32(&[]),
        norm: ConvNormParams::Bias(&[]),
        cin: 0,
        cout: 0,
        k: 0,
        stride: 0,
        pad: 0,
        winograd: false,
    };

    #[allow(clippy::too_many_arguments)]
    fn bind<S: TensorSource<'a>>(
        src: &mut S,
        norm: BackboneNorm,
        conv: &str,
        bn: &str,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
        winograd: bool,
    ) -> Result<Self, Error> {
        let w = if winograd {
            src.take_weights(
                &tname!("{conv}.winograd"),
                &[WINOGRAD_POINTS * cout, cin],
                0,
            )?
        } else {
            src.take_weights(&tname!("{conv}.weight"), &[cout, cin, k, k], 0)?
        };
        let norm = match norm {
            BackboneNorm::FoldedBatchNorm => {
                ConvNormParams::Bias(src.take(&tname!("{conv}.bias"), &[cout])?)
            }
            BackboneNorm::GroupNorm => {
                let g = src.take(&tname!("{bn}.weight"), &[cout])?;
                let be = src.take(&tname!("{bn}.bias"), &[cout])?;
                ConvNormParams::GroupNorm(g, be)
            }
        };
        // trunk channels ≤ 2048, kernels ≤ 7, strides ≤ 2, padding ≤ 3: every field fits
        Ok(ConvNorm {
            w,
            norm,
            cin: cin as u16,
            cout: cout as u16,
            k: k as u8,
            stride: stride as u8,
            pad: pad as u8,
            winograd,
        })
    }

    /// The conv's geometry on an (h, w) input.
    fn shape(&self, h: usize, w: usize) -> Conv2dShape {
        Conv2dShape {
            cin: self.cin as usize,
            h,
            w,
            cout: self.cout as usize,
            k: self.k as usize,
            stride: self.stride as usize,
            pad: self.pad as usize,
        }
    }

    /// The folded BatchNorm bias, if any.
    fn bias(&self) -> Option<&'a [f32]> {
        match self.norm {
            ConvNormParams::Bias(b) => Some(b),
            ConvNormParams::GroupNorm(..) => None,
        }
    }

    /// conv → norm, into `y`, through the padded kernel and its op-local `scratch` (a 1×1
    /// stride-1 conv runs as a plain GEMM and takes none); returns the output (h, w).
    fn run(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        scratch: &mut [f32],
        y: &mut [f32],
    ) -> (usize, usize) {
        let s = self.shape(h, w);
        let y = &mut y[..s.out_len()];
        let b = self.bias();
        if self.winograd {
            conv3x3_winograd(x, (s.cin, h, w), &self.w, s.cout, b, scratch, y);
        } else if s.k == 1 && s.stride == 1 && s.pad == 0 {
            conv2d(x, s, &self.w, b, y);
        } else {
            conv2d_padded(x, s, &self.w, b, scratch, y);
        }
        self.norm(s, y)
    }

    /// [`ConvNorm::run`] on an input the caller wrote padded (the stem's).
    fn run_prepadded(&self, xp: &[f32], h: usize, w: usize, y: &mut [f32]) -> (usize, usize) {
        let s = self.shape(h, w);
        let y = &mut y[..s.out_len()];
        conv2d_prepadded(xp, s, &self.w, self.bias(), y);
        self.norm(s, y)
    }

    fn norm(&self, s: Conv2dShape, y: &mut [f32]) -> (usize, usize) {
        if let ConvNormParams::GroupNorm(g, b) = self.norm {
            group_norm(y, s.cout, backbone_groups(s.cout), g, b, NORM_EPS);
        }
        s.out_hw()
    }
}

/// A torchvision BasicBlock or Bottleneck.
#[derive(Clone, Copy, Debug)]
pub struct Block<'a> {
    /// BasicBlock: 3×3 (stride 2 in the first block of layers 2–4) + norm + ReLU.
    /// Bottleneck: 1×1 (block input → width) + norm + ReLU.
    pub conv1: ConvNorm<'a>,
    /// BasicBlock: 3×3 + norm. Bottleneck: 3×3 (width → width; stride 2 in the first block of
    /// layers 2–4) + norm + ReLU.
    pub conv2: ConvNorm<'a>,
    /// Bottleneck: 1×1 (width → 4·width) + norm; `None` in a BasicBlock.
    pub conv3: Option<ConvNorm<'a>>,
    /// 1×1 projection (stride 2 in layers 2–4) of the identity, first block of layers 2–4 (and
    /// of layer 1 for Bottlenecks).
    pub downsample: Option<ConvNorm<'a>>,
}

impl Block<'_> {
    const EMPTY: Block<'static> = Block {
        conv1: ConvNorm::EMPTY,
        conv2: ConvNorm::EMPTY,
        conv3: None,
        downsample: None,
    };
}

/// One camera's encoder, borrowing its weights from the blob.
#[derive(Clone, Debug)]
pub struct Encoder<'a, const B: usize = MAX_BLOCKS> {
    stem: ConvNorm<'a>,
    /// The trunk's blocks in execution order; the first `n_blocks` are bound (room for `B`: a
    /// trunk with more is refused when binding).
    blocks: [Block<'a>; B],
    n_blocks: usize,
    /// Channels of the trunk's output map.
    out_channels: usize,
    kp_w: Weights<'a>,
    kp_b: &'a [f32],
    out_w: Weights<'a>,
    out_b: &'a [f32],
    keypoints: usize,
}

impl<'a, const B: usize> Encoder<'a, B> {
    /// An encoder with nothing bound, for [`Encoder::bind_into`] to fill in place.
    pub const EMPTY: Encoder<'static, B> = Encoder {
        stem: ConvNorm::EMPTY,
        blocks: [Block::EMPTY; B],
        n_blocks: 0,
        out_channels: 0,
        kp_w: Weights::F32(&[]),
        kp_b: &[],
        out_w: Weights::F32(&[]),
        out_b: &[],
        keypoints: 0,
    };

    /// Takes the encoder's tensors from `src`, in order, under `prefix` (`rgb_encoder` or
    /// `rgb_encoder.<i>`).
    pub fn bind<S: TensorSource<'a>>(
        src: &mut S,
        cfg: &ModelConfig,
        prefix: &str,
    ) -> Result<Self, Error> {
        let mut e = Encoder::EMPTY;
        e.bind_into(src, cfg, prefix)?;
        Ok(e)
    }

    /// [`Encoder::bind`] into `self`, in place (an [`Encoder`] with room for [`MAX_BLOCKS`]
    /// blocks is 16 KB: its blocks are written where they stay rather than built and moved).
    /// `InvalidField` (`vision_backbone`) for a trunk of more than `B` blocks, before anything
    /// is bound; on another error `self` is left partly bound.
    pub fn bind_into<S: TensorSource<'a>>(
        &mut self,
        src: &mut S,
        cfg: &ModelConfig,
        prefix: &str,
    ) -> Result<(), Error> {
        let enc = &cfg.encoder;
        let norm = enc.norm;
        let backbone = enc.backbone;
        if backbone.blocks() > B {
            return Err(Error::InvalidField {
                field: "vision_backbone",
                reason: "the trunk has more blocks than this Policy's block bound (Policy<'_, B>)",
            });
        }
        let bb = tname!("{prefix}.backbone");
        let stem = ConvNorm::bind(
            src,
            norm,
            &tname!("{bb}.0"),
            &tname!("{bb}.1"),
            IMAGE_CHANNELS,
            64,
            7,
            2,
            STEM_PAD,
            false,
        )?;
        self.stem = stem;
        let mut n_blocks = 0;
        let mut cin = 64;
        for (layer, &width) in LAYER_CHANNELS.iter().enumerate() {
            let cout = backbone.layer_out(layer);
            for b in 0..backbone.layers()[layer] {
                let stride = Backbone::stride(layer, b);
                let p = tname!("{bb}.{}.{b}", layer + 4);
                let bin = if b == 0 { cin } else { cout };
                let conv = |src: &mut S, i: usize, (ci, co, k, s): (usize, usize, usize, usize)| {
                    ConvNorm::bind(
                        src,
                        norm,
                        &tname!("{p}.conv{i}"),
                        &tname!("{p}.bn{i}"),
                        ci,
                        co,
                        k,
                        s,
                        k / 2,
                        enc.winograd(layer, b, i),
                    )
                };
                let block = if backbone.bottleneck() {
                    Block {
                        conv1: conv(src, 1, (bin, width, 1, 1))?,
                        conv2: conv(src, 2, (width, width, 3, stride))?,
                        conv3: Some(conv(src, 3, (width, cout, 1, 1))?),
                        downsample: None,
                    }
                } else {
                    Block {
                        conv1: conv(src, 1, (bin, cout, 3, stride))?,
                        conv2: conv(src, 2, (cout, cout, 3, 1))?,
                        conv3: None,
                        downsample: None,
                    }
                };
                let downsample = if backbone.has_downsample(layer, b) {
                    Some(ConvNorm::bind(
                        src,
                        norm,
                        &tname!("{p}.downsample.0"),
                        &tname!("{p}.downsample.1"),
                        bin,
                        cout,
                        1,
                        stride,
                        0,
                        false,
                    )?)
                } else {
                    None
                };
                // at most B: checked above
                if let Some(slot) = self.blocks.get_mut(n_blocks) {
                    *slot = Block {
                        downsample,
                        ..block
                    };
                }
                n_blocks += 1;
            }
            cin = cout;
        }
        let out_channels = backbone.out_channels();
        let k = enc.num_keypoints as usize;
        let kp_w = src.take_weights(
            &tname!("{prefix}.pool.nets.weight"),
            &[k, out_channels, 1, 1],
            0,
        )?;
        let kp_b = src.take(&tname!("{prefix}.pool.nets.bias"), &[k])?;
        let out_w = src.take_weights(&tname!("{prefix}.out.weight"), &[2 * k, 2 * k], 0)?;
        let out_b = src.take(&tname!("{prefix}.out.bias"), &[2 * k])?;
        self.n_blocks = n_blocks.min(B);
        self.out_channels = out_channels;
        (self.kp_w, self.kp_b, self.out_w, self.out_b) = (kp_w, kp_b, out_w, out_b);
        self.keypoints = k;
        Ok(())
    }

    /// u8 HWC → f32/255 → normalise → resize to `(rh, rw)` ([`crate::resize`]: width pass, then
    /// height pass, each skipped where the side is unchanged) → centre crop, written CHW into
    /// `img` with the stem's zero border. Only the crop's columns and rows are computed.
    fn resize_crop(
        &self,
        cfg: &ModelConfig,
        norm: &Norm,
        plan: &Plan,
        frame: &[u8],
        work: &mut [f32],
        (rh, rw): (usize, usize),
    ) {
        let ids = &plan.encoder;
        let (eh, ew) = cfg.image.encoder_hw();
        let (top, left) = cfg.image.crop_origin();
        let (fh, fw) = (cfg.image.height as usize, cfg.image.width as usize);
        let (ph, pw) = (eh + 2 * STEM_PAD, ew + 2 * STEM_PAD);
        let img_len = padded_len(IMAGE_CHANNELS, eh, ew, STEM_PAD);
        let [t, img] = plan.bufs(work, [ids.resized, ids.img]);
        let t = &mut t[..IMAGE_CHANNELS * fh * ew];
        let img = &mut img[..img_len];
        let px = |y: usize, x: usize, ch: usize| {
            normalize(
                norm,
                ch,
                frame[(y * fw + x) * IMAGE_CHANNELS + ch] as f32 / 255.0,
            )
        };
        let mut w = [0.0f32; MAX_RESIZE_TAPS];
        // width pass: t[ch][y][ox] for the crop's columns left..left + ew
        for ox in 0..ew {
            let (lo, n) = if rw == fw {
                (left + ox, 1)
            } else {
                taps(fw, rw, left + ox, &mut w)
            };
            for y in 0..fh {
                for ch in 0..IMAGE_CHANNELS {
                    t[(ch * fh + y) * ew + ox] = if rw == fw {
                        px(y, lo, ch)
                    } else {
                        apply(&w[..n], |j| px(y, lo + j, ch))
                    };
                }
            }
        }
        // height pass into the padded input, rows top..top + eh
        img.fill(0.0);
        for oy in 0..eh {
            let (lo, n) = if rh == fh {
                (top + oy, 1)
            } else {
                taps(fh, rh, top + oy, &mut w)
            };
            for ch in 0..IMAGE_CHANNELS {
                let d0 = (ch * ph + oy + STEM_PAD) * pw + STEM_PAD;
                let src = &t[ch * fh * ew..(ch + 1) * fh * ew];
                for (ox, d) in img[d0..d0 + ew].iter_mut().enumerate() {
                    *d = if rh == fh {
                        src[lo * ew + ox]
                    } else {
                        apply(&w[..n], |j| src[(lo + j) * ew + ox])
                    };
                }
            }
        }
    }

    /// Encodes one u8 HWC frame into `out` (2K features). `work` is the plan's work region;
    /// every buffer comes from `plan` ([`crate::arena::EncoderIds`]).
    pub fn forward(
        &self,
        cfg: &ModelConfig,
        norm: &Norm,
        plan: &Plan,
        frame: &[u8],
        work: &mut [f32],
        out: &mut [f32],
    ) {
        let ids = &plan.encoder;
        let (eh, ew) = cfg.image.encoder_hw();
        let (top, left) = cfg.image.crop_origin();
        let fw = cfg.image.width as usize;

        // u8 HWC → f32/255 → normalise → crop, written CHW (normalising first then cropping, as
        // LeRobot does, gives the same values as cropping first), with the stem's zero border
        // of STEM_PAD on each side and the padded kernel's zero tail.
        let (ph, pw) = (eh + 2 * STEM_PAD, ew + 2 * STEM_PAD);
        let img_len = padded_len(IMAGE_CHANNELS, eh, ew, STEM_PAD);
        if let Some((rh, rw)) = cfg.image.resize {
            self.resize_crop(cfg, norm, plan, frame, work, (rh as usize, rw as usize));
        } else {
            let [img] = plan.bufs(work, [ids.img]);
            let img = &mut img[..img_len];
            img.fill(0.0);
            for ch in 0..IMAGE_CHANNELS {
                for y in 0..eh {
                    let src = &frame[((top + y) * fw + left) * IMAGE_CHANNELS..];
                    let d0 = (ch * ph + y + STEM_PAD) * pw + STEM_PAD;
                    for (x, d) in img[d0..d0 + ew].iter_mut().enumerate() {
                        let v = src[x * IMAGE_CHANNELS + ch] as f32 / 255.0;
                        *d = normalize(norm, ch, v);
                    }
                }
            }
        }

        // Stem: conv 7×7/2 → norm → ReLU → maxpool 3×3/2.
        let [img, a] = plan.bufs(work, [ids.img, ids.stem]);
        let (h1, w1) = self.stem.run_prepadded(&img[..img_len], eh, ew, a);
        relu_inplace(&mut a[..64 * h1 * w1]);
        let (hp, wp) = ((h1 - 1) / 2 + 1, (w1 - 1) / 2 + 1);
        let [a, p] = plan.bufs(work, [ids.stem, ids.pool]);
        max_pool2d_3x3s2p1(&a[..64 * h1 * w1], 64, h1, w1, &mut p[..64 * hp * wp]);

        // Layers 1–4.
        let mut x = ids.pool;
        let (mut hh, mut ww, mut ch) = (hp, wp, 64usize);
        for (blk, bi) in self.blocks[..self.n_blocks].iter().zip(&ids.blocks) {
            let [xb, h, px] = plan.bufs(work, [x, bi.h, bi.px]);
            let (h1, w1) = blk.conv1.run(&xb[..ch * hh * ww], hh, ww, px, h);
            let n1 = blk.conv1.cout as usize * h1 * w1;
            relu_inplace(&mut h[..n1]);
            let (h2, w2, cout) = match &blk.conv3 {
                Some(c3) => {
                    let [h, h2b, ph] = plan.bufs(work, [bi.h, bi.h2, bi.ph]);
                    let (h2, w2) = blk.conv2.run(&h[..n1], h1, w1, ph, h2b);
                    let n2 = blk.conv2.cout as usize * h2 * w2;
                    relu_inplace(&mut h2b[..n2]);
                    let [h2b, o] = plan.bufs(work, [bi.h2, bi.o]);
                    c3.run(&h2b[..n2], h2, w2, &mut [], o);
                    (h2, w2, c3.cout as usize)
                }
                None => {
                    let [h, o, ph] = plan.bufs(work, [bi.h, bi.o, bi.ph]);
                    let (h2, w2) = blk.conv2.run(&h[..n1], h1, w1, ph, o);
                    (h2, w2, blk.conv2.cout as usize)
                }
            };
            let n = cout * h2 * w2;
            match &blk.downsample {
                Some(ds) => {
                    let [xb, o, d, pd] = plan.bufs(work, [x, bi.o, bi.d, bi.pd]);
                    ds.run(&xb[..ch * hh * ww], hh, ww, pd, d);
                    for (ov, dv) in o[..n].iter_mut().zip(&d[..n]) {
                        *ov += *dv;
                    }
                }
                None => {
                    let [xb, o] = plan.bufs(work, [x, bi.o]);
                    for (ov, xv) in o[..n].iter_mut().zip(&xb[..n]) {
                        *ov += *xv;
                    }
                }
            }
            let [o] = plan.bufs(work, [bi.o]);
            relu_inplace(&mut o[..n]);
            x = bi.o;
            (hh, ww, ch) = (h2, w2, cout);
        }

        // SpatialSoftmax over the (C, hh, ww) map in x (C = 512, or 2048 after Bottlenecks).
        let k = self.keypoints;
        let c = self.out_channels;
        let hw = hh * ww;
        let [xb, logits] = plan.bufs(work, [x, ids.logits]);
        let logits = &mut logits[..k * hw];
        let s = Conv2dShape {
            cin: c,
            h: hh,
            w: ww,
            cout: k,
            k: 1,
            stride: 1,
            pad: 0,
        };
        conv2d(&xb[..c * hw], s, &self.kp_w, Some(self.kp_b), logits);
        let [logits, kps] = plan.bufs(work, [ids.logits, ids.kps]);
        let kps = &mut kps[..2 * k];
        for (j, row) in logits[..k * hw].chunks_exact_mut(hw).enumerate() {
            let m = row
                .iter()
                .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
            let sum = exp_shift_sum(row, m);
            let (mut ex, mut ey) = (0.0f32, 0.0f32);
            for (p, v) in row.iter().enumerate() {
                let a = *v / sum;
                ex += a * grid_coord(ww, p % ww);
                ey += a * grid_coord(hh, p / ww);
            }
            kps[2 * j] = ex;
            kps[2 * j + 1] = ey;
        }
        let [kps] = plan.bufs(work, [ids.kps]);
        let out = &mut out[..2 * k];
        linear(&kps[..2 * k], &self.out_w, Some(self.out_b), out);
        relu_inplace(out);
    }
}

/// `numpy.linspace(-1, 1, n)[i]` computed in f64 (start + i·step, the last element exactly 1),
/// cast to f32, as LeRobot's SpatialSoftmax builds `pos_grid`.
pub fn grid_coord(n: usize, i: usize) -> f32 {
    if n == 1 {
        return -1.0;
    }
    if i == n - 1 {
        return 1.0;
    }
    let step = 2.0f64 / (n - 1) as f64;
    (i as f64 * step + -1.0f64) as f32
}

#[cfg(test)]
mod tests {
    use super::grid_coord;

    #[test]
    fn bound_sizes() {
        extern crate std;
        use super::{Block, ConvNorm, Encoder};
        use core::mem::size_of;
        std::println!(
            "size_of: ConvNorm {} B, Block {} B, Encoder {} B ({} blocks)",
            size_of::<ConvNorm>(),
            size_of::<Block>(),
            size_of::<Encoder>(),
            crate::config::MAX_BLOCKS
        );
        #[cfg(target_pointer_width = "64")]
        assert!(size_of::<ConvNorm>() <= 80);
    }

    #[test]
    fn linspace_grid() {
        assert_eq!(
            [grid_coord(3, 0), grid_coord(3, 1), grid_coord(3, 2)],
            [-1.0, 0.0, 1.0]
        );
        assert_eq!([grid_coord(2, 0), grid_coord(2, 1)], [-1.0, 1.0]);
        // numpy.linspace(-1, 1, 7).astype(np.float32)[1] == -0.6666667
        assert_eq!(grid_coord(7, 1), -0.666_666_7_f32);
    }
}
