//! Single model calls outside the queues, for diagnostics and latency budgeting: one UNet call
//! on the last chunk's conditioning, one frame through a camera's encoder.
#![forbid(unsafe_code)]

use super::model::encode_camera;
use super::observation::check_len;
use super::regions::regions;
use super::Policy;
use crate::error::Error;

impl<'a, const B: usize> Policy<'a, B> {
    /// One UNet call at DDIM step index `step` on `sample` (horizon × action_dim) with the last
    /// chunk's global_cond, into `out`; for latency budgeting and diagnostics.
    pub fn unet_step(&mut self, step: usize, sample: &[f32], out: &mut [f32]) -> Result<(), Error> {
        let cfg = &self.header.model;
        let n = cfg.chunk_len();
        check_len("sample", n, sample.len())?;
        check_len("model output", n, out.len())?;
        if step >= self.header.schedule.steps.len() {
            return Err(Error::InputSize {
                what: "step index (must be below the DDIM step count)",
                expected: self.header.schedule.steps.len() as u32,
                got: step as u32,
            });
        }
        let g = cfg.global_cond_dim();
        let r = regions(self.mem, &self.plan);
        self.unet
            .forward(cfg, &self.plan, step, sample, &r.cond[..g], r.work, out);
        // the work region now holds this call's tensors: a chunk paused inside a step is gone
        if self.job.is_some_and(|c| c.op > 0) {
            self.job = None;
            self.job_tick = None;
        }
        Ok(())
    }

    /// Encodes one frame (u8 HWC) of the first camera into `out` (feature_dim values), outside
    /// the queues; for diagnostics such as NC metrics on encoder features.
    pub fn encode_frame(&mut self, image: &[u8], out: &mut [f32]) -> Result<(), Error> {
        self.encode_camera_frame(0, image, out)
    }

    /// [`encode_frame`](Policy::encode_frame) for camera `camera` (its encoder and image
    /// statistics); `InputSize` for a camera the model does not have.
    pub fn encode_camera_frame(
        &mut self,
        camera: usize,
        image: &[u8],
        out: &mut [f32],
    ) -> Result<(), Error> {
        let cfg = &self.header.model;
        if camera >= cfg.n_cameras as usize {
            return Err(Error::InputSize {
                what: "camera index (must be below the camera count)",
                expected: cfg.n_cameras as u32,
                got: camera.min(u32::MAX as usize) as u32,
            });
        }
        check_len("image", self.plan.frame_len, image.len())?;
        check_len("feature output", cfg.feature_dim(), out.len())?;
        let r = regions(self.mem, &self.plan);
        encode_camera(
            &self.encoders,
            cfg,
            &self.header.norm,
            &self.plan,
            camera,
            image,
            r.work,
            out,
        );
        Ok(())
    }
}
