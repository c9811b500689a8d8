//! ConditionalUnet1D as LeRobot builds it (`DiffusionConditionalUnet1d`), for any `down_dims`,
//! kernel size, `n_groups`, step embedding size and FiLM mode, with its quirks: skips pushed
//! after each level's two blocks and popped LIFO, the level-0 skip never used, every up
//! level upsampling (the `is_last` test never fires there), and the final Conv1dBlock always
//! using 8 groups.
//!
//! The timestep embedding MLP (sinusoidal → Linear → Mish → Linear) depends only on the fixed
//! DDIM timesteps, so the converter evaluates it and stores its outputs (`unet.step_embedding`,
//! one row per DDIM step). Mish(cond) is the same vector for every block of one step, so it is
//! computed once per step.
#![forbid(unsafe_code)]

use crate::arena::{Plan, ResIds};
use crate::config::{ModelConfig, MAX_LEVELS};
use crate::error::Error;
use crate::kernels::{conv1d, conv_transpose1d_k4s2p1, group_norm, linear, mish_inplace};
use crate::planner::Tid;
use crate::tname;
use crate::weights::{TensorSource, Weights};
use core::ops::Range;
use heapless::Vec;

/// Ops of one residual block in the plan's graph: conv1, FiLM, conv2, residual.
const RES_OPS: usize = 4;

/// Walks the UNet's ops in the plan's order and says which of them to run: those whose
/// index lies in `want`.
struct OpCursor {
    next: usize,
    want: Range<usize>,
}

impl OpCursor {
    /// Whether the next op runs; moves past it.
    fn take(&mut self) -> bool {
        let k = self.next;
        self.next += 1;
        self.want.contains(&k)
    }
    /// Whether any of the next `n` ops runs (without moving).
    fn any(&self, n: usize) -> bool {
        self.next < self.want.end && self.want.start < self.next + n
    }
    fn skip(&mut self, n: usize) {
        self.next += n;
    }
}

/// GroupNorm eps in the UNet.
const GN_EPS: f32 = 1e-5;
/// Groups of the final Conv1dBlock (LeRobot leaves it at the default).
pub const FINAL_GROUPS: usize = 8;

/// Conv1d(k, same padding) → GroupNorm → Mish.
#[derive(Clone, Copy, Debug)]
pub struct Conv1dBlock<'a> {
    w: Weights<'a>,
    b: &'a [f32],
    gn_w: &'a [f32],
    gn_b: &'a [f32],
    cin: usize,
    cout: usize,
    k: usize,
    groups: usize,
}

impl<'a> Conv1dBlock<'a> {
    fn bind<S: TensorSource<'a>>(
        src: &mut S,
        p: &str,
        cin: usize,
        cout: usize,
        k: usize,
        groups: usize,
    ) -> Result<Self, Error> {
        Ok(Conv1dBlock {
            w: src.take_weights(&tname!("{p}.block.0.weight"), &[cout, cin, k], 0)?,
            b: src.take(&tname!("{p}.block.0.bias"), &[cout])?,
            gn_w: src.take(&tname!("{p}.block.1.weight"), &[cout])?,
            gn_b: src.take(&tname!("{p}.block.1.bias"), &[cout])?,
            cin,
            cout,
            k,
            groups,
        })
    }
    fn run(&self, x: &[f32], t: usize, scratch: &mut [f32], y: &mut [f32]) {
        let y = &mut y[..self.cout * t];
        conv1d(
            &x[..self.cin * t],
            self.cin,
            t,
            &self.w,
            Some(self.b),
            self.k,
            1,
            self.k / 2,
            scratch,
            y,
        );
        group_norm(y, self.cout, self.groups, self.gn_w, self.gn_b, GN_EPS);
        mish_inplace(y);
    }
}

/// `DiffusionConditionalResidualBlock1d`.
#[derive(Clone, Copy, Debug)]
pub struct ResBlock<'a> {
    conv1: Conv1dBlock<'a>,
    conv2: Conv1dBlock<'a>,
    film_w: Weights<'a>,
    film_b: &'a [f32],
    residual: Option<(Weights<'a>, &'a [f32])>,
    film_scale: bool,
}

impl<'a> ResBlock<'a> {
    fn bind<S: TensorSource<'a>>(
        src: &mut S,
        cfg: &ModelConfig,
        p: &str,
        cin: usize,
        cout: usize,
    ) -> Result<Self, Error> {
        let u = &cfg.unet;
        let (k, g) = (u.kernel_size as usize, u.n_groups as usize);
        let conv1 = Conv1dBlock::bind(src, &tname!("{p}.conv1"), cin, cout, k, g)?;
        let film_out = if u.film_scale { 2 * cout } else { cout };
        let film_w = src.take_weights(
            &tname!("{p}.cond_encoder.1.weight"),
            &[film_out, cfg.cond_dim()],
            0,
        )?;
        let film_b = src.take(&tname!("{p}.cond_encoder.1.bias"), &[film_out])?;
        let conv2 = Conv1dBlock::bind(src, &tname!("{p}.conv2"), cout, cout, k, g)?;
        let residual = if cin != cout {
            Some((
                src.take_weights(&tname!("{p}.residual_conv.weight"), &[cout, cin, 1], 0)?,
                src.take(&tname!("{p}.residual_conv.bias"), &[cout])?,
            ))
        } else {
            None
        };
        Ok(ResBlock {
            conv1,
            conv2,
            film_w,
            film_b,
            residual,
            film_scale: u.film_scale,
        })
    }

    /// x (cin, t) → y (cout, t), all buffers taken from `plan` (`ids`, `mcond`: Mish(cond));
    /// its four ops (conv1, FiLM, conv2, residual) run where `cur` says so.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        plan: &Plan,
        work: &mut [f32],
        ids: &ResIds,
        x: Tid,
        t: usize,
        mcond: Tid,
        cur: &mut OpCursor,
    ) {
        let cout = self.conv1.cout;
        let cin = self.conv1.cin;
        let n = cout * t;
        if cur.take() {
            let [xb, h, p1] = plan.bufs(work, [x, ids.h, ids.p1]);
            self.conv1.run(&xb[..cin * t], t, p1, h);
        }
        if cur.take() {
            let [mc, h, film] = plan.bufs(work, [mcond, ids.h, ids.film]);
            let film = &mut film[..self.film_b.len()];
            linear(mc, &self.film_w, Some(self.film_b), film);
            for c in 0..cout {
                let row = &mut h[c * t..(c + 1) * t];
                if self.film_scale {
                    let (sc, bi) = (film[c], film[cout + c]);
                    for v in row {
                        *v = sc * *v + bi;
                    }
                } else {
                    let bi = film[c];
                    for v in row {
                        *v += bi;
                    }
                }
            }
        }
        if cur.take() {
            let [h, y, p2] = plan.bufs(work, [ids.h, ids.y, ids.p2]);
            self.conv2.run(&h[..n], t, p2, y);
        }
        if !cur.take() {
            return;
        }
        match self.residual {
            Some((w, b)) => {
                let [xb, r, y, pr] = plan.bufs(work, [x, ids.r, ids.y, ids.pr]);
                let r = &mut r[..n];
                conv1d(&xb[..cin * t], cin, t, &w, Some(b), 1, 1, 0, pr, r);
                for (a, rv) in y[..n].iter_mut().zip(r.iter()) {
                    *a += *rv;
                }
            }
            None => {
                let [xb, y] = plan.bufs(work, [x, ids.y]);
                for (a, rv) in y[..n].iter_mut().zip(&xb[..n]) {
                    *a += *rv;
                }
            }
        }
    }
}

/// One encoder level: two blocks, then a stride-2 conv (all levels but the last).
#[derive(Clone, Copy, Debug)]
pub struct DownLevel<'a> {
    blocks: [ResBlock<'a>; 2],
    down: Option<(Weights<'a>, &'a [f32])>,
    ch: usize,
}

/// One decoder level: two blocks on [x, skip], then ConvTranspose1d(k4, s2, p1).
#[derive(Clone, Copy, Debug)]
pub struct UpLevel<'a> {
    blocks: [ResBlock<'a>; 2],
    up_w: Weights<'a>,
    up_b: &'a [f32],
    ch: usize,
}

/// The denoiser, borrowing its weights from the blob.
#[derive(Clone, Debug)]
pub struct Unet<'a> {
    step_embedding: &'a [f32],
    down: Vec<DownLevel<'a>, MAX_LEVELS>,
    mid: [ResBlock<'a>; 2],
    up: Vec<UpLevel<'a>, MAX_LEVELS>,
    final_block: Conv1dBlock<'a>,
    final_w: Weights<'a>,
    final_b: &'a [f32],
}

impl<'a> Unet<'a> {
    /// Takes the UNet's tensors from `src`, in order. `n_steps` is the DDIM step count (rows of
    /// the precomputed step embedding).
    pub fn bind<S: TensorSource<'a>>(
        src: &mut S,
        cfg: &ModelConfig,
        n_steps: usize,
    ) -> Result<Self, Error> {
        let u = &cfg.unet;
        let e = u.step_embed_dim as usize;
        let step_embedding = src.take("unet.step_embedding", &[n_steps, e])?;
        let dims: Vec<usize, MAX_LEVELS> = u.down_dims.iter().map(|&d| d as usize).collect();
        let levels = dims.len();
        let a = cfg.action_dim as usize;
        let mut down = Vec::new();
        for l in 0..levels {
            let cin = if l == 0 { a } else { dims[l - 1] };
            let c = dims[l];
            let b0 = ResBlock::bind(src, cfg, &tname!("unet.down_modules.{l}.0"), cin, c)?;
            let b1 = ResBlock::bind(src, cfg, &tname!("unet.down_modules.{l}.1"), c, c)?;
            let dn = if l + 1 < levels {
                Some((
                    src.take_weights(&tname!("unet.down_modules.{l}.2.weight"), &[c, c, 3], 0)?,
                    src.take(&tname!("unet.down_modules.{l}.2.bias"), &[c])?,
                ))
            } else {
                None
            };
            // capacity: levels ≤ MAX_LEVELS (validated)
            let _ = down.push(DownLevel {
                blocks: [b0, b1],
                down: dn,
                ch: c,
            });
        }
        let dl = dims[levels - 1];
        let mid = [
            ResBlock::bind(src, cfg, "unet.mid_modules.0", dl, dl)?,
            ResBlock::bind(src, cfg, "unet.mid_modules.1", dl, dl)?,
        ];
        let mut up = Vec::new();
        for i in 0..levels - 1 {
            // reversed(in_out[1:]): (dim_out, dim_in) = (dims[L-2-i], dims[L-1-i])
            let (dout, din) = (dims[levels - 2 - i], dims[levels - 1 - i]);
            let b0 = ResBlock::bind(src, cfg, &tname!("unet.up_modules.{i}.0"), 2 * din, dout)?;
            let b1 = ResBlock::bind(src, cfg, &tname!("unet.up_modules.{i}.1"), dout, dout)?;
            // ConvTranspose1d stores (C_in, C_out, 4): the output channel is axis 1
            let up_w =
                src.take_weights(&tname!("unet.up_modules.{i}.2.weight"), &[dout, dout, 4], 1)?;
            let up_b = src.take(&tname!("unet.up_modules.{i}.2.bias"), &[dout])?;
            let _ = up.push(UpLevel {
                blocks: [b0, b1],
                up_w,
                up_b,
                ch: dout,
            });
        }
        let d0 = dims[0];
        let k = u.kernel_size as usize;
        let final_block = Conv1dBlock::bind(src, "unet.final_conv.0", d0, d0, k, FINAL_GROUPS)?;
        let final_w = src.take_weights("unet.final_conv.1.weight", &[a, d0, 1], 0)?;
        let final_b = src.take("unet.final_conv.1.bias", &[a])?;
        Ok(Unet {
            step_embedding,
            down,
            mid,
            up,
            final_block,
            final_w,
            final_b,
        })
    }

    #[allow(clippy::too_many_arguments)]
    /// One UNet call at DDIM step `step`: `sample` (horizon, A) → `out` (horizon, A).
    /// `global_cond` has `cfg.global_cond_dim()` entries; `work` is the plan's work region,
    /// every buffer comes from `plan` ([`crate::arena::UnetIds`]).
    pub fn forward(
        &self,
        cfg: &ModelConfig,
        plan: &Plan,
        step: usize,
        sample: &[f32],
        global_cond: &[f32],
        work: &mut [f32],
        out: &mut [f32],
    ) {
        self.forward_ops(
            cfg,
            plan,
            step,
            sample,
            global_cond,
            work,
            out,
            0..plan.unet_ops,
        );
    }

    #[allow(clippy::too_many_arguments)]
    /// The UNet ops `ops` (indices into the plan's UNet ops, [`Plan::unet_ops`] in all) of one
    /// call at DDIM step `step`: running `0..a`, then `a..b`, …, then `..unet_ops` in separate
    /// calls gives the bits of one [`Unet::forward`], provided the work region's tensors kept
    /// across each pause are left alone in between (what a [`Pauses::Ops`] plan guarantees
    /// for encoder runs). `sample` is read by the op at index 1, `global_cond` by op 0, `out`
    /// written by the last.
    ///
    /// [`Pauses::Ops`]: crate::arena::Pauses::Ops
    pub fn forward_ops(
        &self,
        cfg: &ModelConfig,
        plan: &Plan,
        step: usize,
        sample: &[f32],
        global_cond: &[f32],
        work: &mut [f32],
        out: &mut [f32],
        ops: Range<usize>,
    ) {
        let ids = &plan.unet;
        let t0 = cfg.horizon as usize;
        let a = cfg.action_dim as usize;
        let e = cfg.unet.step_embed_dim as usize;
        let mut cur = OpCursor { next: 0, want: ops };

        // cond = [step embedding, global_cond]; every block applies Mish to it first.
        if cur.take() {
            let [mcond] = plan.bufs(work, [ids.mcond]);
            mcond[..e].copy_from_slice(&self.step_embedding[step * e..(step + 1) * e]);
            mcond[e..e + global_cond.len()].copy_from_slice(global_cond);
            mish_inplace(&mut mcond[..e + global_cond.len()]);
        }

        // (T, A) → (A, T)
        if cur.take() {
            let [xin] = plan.bufs(work, [ids.xin]);
            for tt in 0..t0 {
                for c in 0..a {
                    xin[c * t0 + tt] = sample[tt * a + c];
                }
            }
        }
        let mut x = ids.xin;
        let mut t = t0;
        let mut bi = 0;
        let block = |blk: &ResBlock<'a>,
                     bi: usize,
                     x: Tid,
                     t: usize,
                     work: &mut [f32],
                     cur: &mut OpCursor| {
            if cur.any(RES_OPS) {
                blk.run(plan, work, &ids.blocks[bi], x, t, ids.mcond, cur);
            } else {
                cur.skip(RES_OPS);
            }
            ids.blocks[bi].y
        };
        for (l, lv) in self.down.iter().enumerate() {
            for blk in &lv.blocks {
                x = block(blk, bi, x, t, work, &mut cur);
                bi += 1;
            }
            // the output stays alive as a skip (level 0's is pushed but never popped)
            if let Some((w, b)) = lv.down {
                let n = lv.ch * t;
                let to = t / 2;
                let o = ids.down[l];
                if cur.take() {
                    let [xb, y, sc] = plan.bufs(work, [x, o, ids.pdown[l]]);
                    conv1d(
                        &xb[..n],
                        lv.ch,
                        t,
                        &w,
                        Some(b),
                        3,
                        2,
                        1,
                        sc,
                        &mut y[..lv.ch * to],
                    );
                }
                x = o;
                t = to;
            }
        }
        for blk in &self.mid {
            x = block(blk, bi, x, t, work, &mut cur);
            bi += 1;
        }
        let mut ch = cfg.unet.down_dims[self.down.len() - 1] as usize;
        for (i, lv) in self.up.iter().enumerate() {
            // x = cat([x, skip], channels): x was written into the front of its buffer
            if cur.take() {
                let [xb, sk] = plan.bufs(work, [x, ids.skip[i]]);
                let n = sk.len();
                xb[ch * t..ch * t + n].copy_from_slice(sk);
            }
            for blk in &lv.blocks {
                x = block(blk, bi, x, t, work, &mut cur);
                bi += 1;
            }
            if cur.take() {
                let [xb, y, sc] = plan.bufs(work, [x, ids.up[i], ids.pup[i]]);
                conv_transpose1d_k4s2p1(
                    &xb[..lv.ch * t],
                    lv.ch,
                    t,
                    &lv.up_w,
                    lv.up_b,
                    sc,
                    &mut y[..lv.ch * 2 * t],
                );
            }
            x = ids.up[i];
            t *= 2;
            ch = lv.ch;
        }
        let d0 = self.final_block.cout;
        if cur.take() {
            let [xb, f, sc] = plan.bufs(work, [x, ids.fin_f, ids.pfin_f]);
            self.final_block.run(&xb[..d0 * t], t, sc, f);
        }
        if cur.take() {
            let [f, o, sc] = plan.bufs(work, [ids.fin_f, ids.fin_o, ids.pfin_o]);
            conv1d(
                &f[..d0 * t],
                d0,
                t,
                &self.final_w,
                Some(self.final_b),
                1,
                1,
                0,
                sc,
                &mut o[..a * t],
            );
        }
        // (A, T) → (T, A)
        if cur.take() {
            let [o] = plan.bufs(work, [ids.fin_o]);
            for tt in 0..t {
                for c in 0..a {
                    out[tt * a + c] = o[c * t + tt];
                }
            }
        }
        debug_assert_eq!(
            cur.next, plan.unet_ops,
            "the UNet's ops and the plan's drifted apart"
        );
    }
}
