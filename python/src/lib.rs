//! `wrist._wrist`: the wrist runtime as a Python extension module (PyO3, abi3).
//!
//! One [`PyPolicy`] owns a copy of the blob and its arena (64-byte aligned, allocated once when
//! the policy is made) and the input buffers of one call, so a call allocates nothing on the
//! Rust side. Every call copies its NumPy inputs into those buffers, releases the GIL, runs the
//! runtime, and converts any runtime error into a typed Python exception; a Rust panic is caught
//! at this boundary and raised as `WristError` (it never unwinds into the interpreter).
#![deny(unsafe_op_in_unsafe_fn)]

use std::panic::{catch_unwind, AssertUnwindSafe};

use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PySequence};
use wrist_runtime::blob::Trust;
use wrist_runtime::config::ModelConfig;
use wrist_runtime::rng::NoiseRng;
use wrist_runtime::signature::{self, PublicKey};
use wrist_runtime::{Error, Observation, Policy};

create_exception!(
    wrist,
    WristError,
    PyException,
    "Any error of the wrist runtime (the base of the others)."
);
create_exception!(
    wrist,
    BlobError,
    WristError,
    "The blob is not a valid wrist policy (format, checksum, header, tensors, arena size)."
);
create_exception!(
    wrist,
    TrustError,
    WristError,
    "The blob is refused by the trust given: unsigned, untrusted or revoked signer, bad \
     signature, a security counter below the minimum, or another policy identity."
);
create_exception!(
    wrist,
    InputError,
    WristError,
    "An input has the wrong type, dtype, shape or size, or holds NaN or infinity."
);

/// The Python exception for a runtime error (its message is the runtime's own text).
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Unsigned
        | Error::UntrustedSigner { .. }
        | Error::BadSignature
        | Error::SignatureSection { .. }
        | Error::UnsupportedSignature { .. }
        | Error::RevokedSigner { .. }
        | Error::Rollback { .. }
        | Error::WrongPolicy => TrustError::new_err(msg),
        Error::InputSize { .. }
        | Error::NonFiniteInput { .. }
        | Error::UnknownCamera
        | Error::NoObservation => InputError::new_err(msg),
        _ => BlobError::new_err(msg),
    }
}

/// Runs `f` with the GIL released; a panic inside becomes `WristError`.
fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error> + Send) -> PyResult<T> {
    let r = py.detach(move || catch_unwind(AssertUnwindSafe(f)));
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(py_err(e)),
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into());
            Err(WristError::new_err(format!(
                "internal error in the wrist runtime (a Rust panic, caught): {what}"
            )))
        }
    }
}

#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Block([u8; 64]);

/// A 64-byte aligned byte buffer whose address never changes (the policy borrows it).
struct Buf {
    ptr: *mut [Block],
    len: usize,
}

impl Buf {
    fn zeroed(len: usize) -> Buf {
        let b = vec![Block([0; 64]); len.div_ceil(64).max(1)].into_boxed_slice();
        Buf {
            ptr: Box::into_raw(b),
            len,
        }
    }
    /// The bytes, for as long as the caller keeps `self` alive and does not use another view.
    ///
    /// # Safety
    /// The returned slice must not outlive `self`, and no other slice of the buffer may be used
    /// while it is.
    unsafe fn bytes_mut<'x>(&self) -> &'x mut [u8] {
        // SAFETY: ptr came from Box::into_raw of at least `len` bytes and lives until Drop; the
        // caller promises the exclusivity and lifetime.
        unsafe { std::slice::from_raw_parts_mut(self.ptr as *mut u8, self.len) }
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        // SAFETY: ptr came from Box::into_raw and is freed once, here.
        unsafe { drop(Box::from_raw(self.ptr)) }
    }
}

/// A blob's bytes, 64-byte aligned, immutable and shared by every `Policy` made from it.
///
/// `Blob(path_or_bytes)`: read (or copied) once; many policies of one blob (one per environment
/// of a batch, say) then share these bytes instead of holding a copy each.
#[pyclass(name = "Blob", module = "wrist", frozen)]
struct PyBlob {
    buf: Buf,
}

// SAFETY: the buffer is written once, in `PyBlob::from_bytes`, before the object is shared, and
// only read afterwards.
unsafe impl Send for PyBlob {}
unsafe impl Sync for PyBlob {}

impl PyBlob {
    fn from_bytes(bytes: &[u8]) -> PyBlob {
        let buf = Buf::zeroed(bytes.len());
        // SAFETY: the only view of the fresh buffer, ended before `buf` is returned.
        unsafe { buf.bytes_mut() }.copy_from_slice(bytes);
        PyBlob { buf }
    }
    /// The bytes, for as long as the object lives.
    ///
    /// # Safety
    /// The caller keeps a reference to the object (a `Py<PyBlob>`) for as long as it uses the
    /// slice; the bytes are never written after construction.
    unsafe fn bytes_static(&self) -> &'static [u8] {
        // SAFETY: see above; `buf` lives (unmoved, it is a pointer) until the object is freed.
        unsafe { self.buf.bytes_mut() }
    }
}

fn read_blob_arg(blob: &Bound<'_, PyAny>) -> PyResult<Vec<u8>> {
    if let Ok(b) = blob.cast::<PyBytes>() {
        Ok(b.as_bytes().to_vec())
    } else if let Ok(p) = blob.extract::<std::path::PathBuf>() {
        std::fs::read(&p).map_err(|e| {
            pyo3::exceptions::PyOSError::new_err(format!("cannot read {}: {e}", p.display()))
        })
    } else {
        Err(InputError::new_err(format!(
            "blob: expected a path, bytes or a wrist.Blob, got {}",
            describe(blob)
        )))
    }
}

#[pymethods]
impl PyBlob {
    #[new]
    fn new(blob: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyBlob::from_bytes(&read_blob_arg(blob)?))
    }
    fn __len__(&self) -> usize {
        self.buf.len
    }
    fn __repr__(&self) -> String {
        format!("wrist.Blob({} bytes)", self.buf.len)
    }
}

/// The policy with the memory it borrows. `policy` is dropped before the buffers (see Drop).
struct Engine {
    policy: Option<Policy<'static>>,
    cfg: ModelConfig,
    cameras: Vec<String>,
    ddim_steps: usize,
    arena_bytes: usize,
    blob_len: usize,
    signer: Option<(u64, u32, String)>,
    // per-call input buffers (n_obs_steps × each, for predict_chunk's window)
    frames: Vec<Vec<u8>>,
    state: Vec<f32>,
    env: Vec<f32>,
    noise: Vec<f32>,
    action: Vec<f32>,
    chunk: Vec<f32>,
    rng: NoiseRng,
    // kept alive (and unmoved) for the policy that borrows them
    _arena: Buf,
    _blob: Py<PyBlob>,
}

// SAFETY: the only non-Send/Sync fields are the two buffers' raw pointers, which the engine owns
// exclusively (nothing else holds them); the policy's borrows point into those buffers only.
// Python reaches the engine through PyO3's borrow flag (&mut for every call that mutates).
unsafe impl Send for Engine {}
unsafe impl Sync for Engine {}

const fn assert_send_sync<T: Send + Sync>() {}
const _: () = assert_send_sync::<Policy<'static>>();

impl Drop for Engine {
    fn drop(&mut self) {
        self.policy = None; // before `arena` and `blob` free the memory it borrows
    }
}

impl Engine {
    fn new(
        blob: Py<PyBlob>,
        bview: &'static [u8],
        trust: Option<&Trust<'_>>,
    ) -> Result<Engine, Error> {
        let mut signer = None;
        if let Some(t) = trust {
            let s = wrist_runtime::blob::verify_trusted(bview, t)?;
            let id = signature::policy_id_str(&s.policy_id)
                .unwrap_or("")
                .to_string();
            signer = Some((signature::key_id(&s.signer), s.security_counter, id));
        }
        let arena_bytes = Policy::arena_bytes(bview)?;
        let arena = Buf::zeroed(arena_bytes);
        // SAFETY: the engine keeps `arena` (unmoved: Buf is a pointer) for as long as the
        // policy, its only user, borrows it.
        let aview: &'static mut [u8] = unsafe { arena.bytes_mut() };
        // (the signature was verified above: `Policy::new_trusted` is that check, then `new`)
        let policy = Policy::new(bview, aview)?;
        let cfg = policy.config().clone();
        let cameras = policy.camera_keys().map(|s| s.to_string()).collect();
        let ddim_steps = policy.header().schedule.steps.len();
        let n_obs = cfg.n_obs_steps as usize;
        let frames = vec![vec![0u8; cfg.image.frame_bytes()]; cfg.n_cameras as usize * n_obs];
        Ok(Engine {
            state: vec![0.0; cfg.state_dim as usize * n_obs],
            env: vec![0.0; cfg.env_state_dim as usize * n_obs],
            noise: vec![0.0; cfg.chunk_len()],
            action: vec![0.0; cfg.action_dim as usize],
            chunk: vec![0.0; cfg.chunk_len()],
            rng: NoiseRng::new(0),
            policy: Some(policy),
            cfg,
            cameras,
            ddim_steps,
            arena_bytes,
            blob_len: bview.len(),
            signer,
            frames,
            _arena: arena,
            _blob: blob,
        })
    }

    fn policy(&mut self) -> &mut Policy<'static> {
        self.policy.as_mut().expect("the policy lives until drop")
    }

    /// Observation step `s` of the buffers.
    fn select(&mut self, with_noise: bool) -> Result<bool, Error> {
        let cfg = &self.cfg;
        let (sd, ed, nc) = (
            cfg.state_dim as usize,
            cfg.env_state_dim as usize,
            cfg.n_cameras as usize,
        );
        let frames: Vec<&[u8]> = self.frames[..nc].iter().map(|f| f.as_slice()).collect();
        let obs = Observation {
            images: &frames,
            state: &self.state[..sd],
            env_state: &self.env[..ed],
        };
        let noise = with_noise.then_some(self.noise.as_slice());
        let p = self.policy.as_mut().expect("the policy lives until drop");
        let info = p.select_action(&obs, noise, &mut self.action)?;
        Ok(info.chunk_computed)
    }

    fn predict(&mut self, unnormalized: bool) -> Result<(), Error> {
        let cfg = &self.cfg;
        let n_obs = cfg.n_obs_steps as usize;
        let (sd, ed, nc) = (
            cfg.state_dim as usize,
            cfg.env_state_dim as usize,
            cfg.n_cameras as usize,
        );
        let frames: Vec<&[u8]> = self.frames.iter().map(|f| f.as_slice()).collect();
        let window: Vec<Observation<'_>> = (0..n_obs)
            .map(|s| Observation {
                images: &frames[s * nc..(s + 1) * nc],
                state: &self.state[s * sd..(s + 1) * sd],
                env_state: &self.env[s * ed..(s + 1) * ed],
            })
            .collect();
        let p = self.policy.as_mut().expect("the policy lives until drop");
        p.predict_chunk(&window, &self.noise, &mut self.chunk)?;
        if unnormalized {
            let norm = &p.header().norm.action;
            let a = cfg.action_dim as usize;
            for row in self.chunk.chunks_mut(a) {
                wrist_runtime::normalize::unnormalize_vec(norm, row);
            }
        }
        Ok(())
    }
}

/// `(kind, dtype, shape)` of any object, for messages.
fn describe(obj: &Bound<'_, PyAny>) -> String {
    let ty = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    match (obj.getattr("dtype"), obj.getattr("shape")) {
        (Ok(d), Ok(s)) => format!("{ty} of dtype {d} and shape {s}"),
        _ => ty,
    }
}

fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Copies a NumPy array of element type `T` (named `dtype` in messages) and exactly `shape`
/// into `out`; `layout` says what the trailing axes mean ("" or " (HWC RGB)").
fn read_array<T: numpy::Element + Copy>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    dtype: &str,
    layout: &str,
    shape: &[usize],
    out: &mut [T],
) -> PyResult<()> {
    let Ok(a) = obj.cast::<PyArrayDyn<T>>() else {
        return Err(InputError::new_err(format!(
            "{what}: expected a numpy {dtype} array of shape {}{layout}, got {}",
            shape_str(shape),
            describe(obj)
        )));
    };
    if a.shape() != shape {
        return Err(InputError::new_err(format!(
            "{what}: expected a {dtype} array of shape {}{layout}, got shape {}",
            shape_str(shape),
            shape_str(a.shape())
        )));
    }
    let r = a
        .try_readonly()
        .map_err(|e| InputError::new_err(format!("{what}: {e}")))?;
    for (o, v) in out.iter_mut().zip(r.as_array().iter()) {
        *o = *v;
    }
    Ok(())
}

/// Copies a float32 array of exactly `shape` into `out`.
fn read_f32(obj: &Bound<'_, PyAny>, what: &str, shape: &[usize], out: &mut [f32]) -> PyResult<()> {
    read_array(obj, what, "float32", "", shape, out)
}

/// Copies a uint8 HWC frame (or window of frames) of exactly `shape` into `out`.
fn read_u8(obj: &Bound<'_, PyAny>, what: &str, shape: &[usize], out: &mut [u8]) -> PyResult<()> {
    read_array(obj, what, "uint8", " (HWC RGB)", shape, out)
}

/// The items of a list/tuple of per-camera inputs, checked against the camera count.
fn camera_items<'py>(
    images: &Bound<'py, PyAny>,
    n: usize,
    cameras: &[String],
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let seq = images
        .cast::<PySequence>()
        .ok()
        .filter(|_| images.cast::<PyArrayDyn<u8>>().is_err());
    let Some(seq) = seq else {
        return Err(InputError::new_err(format!(
            "images: expected a list of {n} frames (one per camera: {cameras:?}), got {}",
            describe(images)
        )));
    };
    let items: Vec<_> = seq.try_iter()?.collect::<PyResult<_>>()?;
    if items.len() != n {
        return Err(InputError::new_err(format!(
            "images: expected {n} frame(s), one per camera {cameras:?}, got {}",
            items.len()
        )));
    }
    Ok(items)
}

fn key_bytes(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<PublicKey> {
    let bytes: Vec<u8> = if let Ok(b) = obj.cast::<PyBytes>() {
        b.as_bytes().to_vec()
    } else if let Ok(p) = obj.extract::<std::path::PathBuf>() {
        std::fs::read(&p)
            .map_err(|e| InputError::new_err(format!("{what}: cannot read {}: {e}", p.display())))?
    } else {
        return Err(InputError::new_err(format!(
            "{what}: expected 32 key bytes, a .pub file's bytes or a path, got {}",
            describe(obj)
        )));
    };
    if let Ok(k) = <PublicKey>::try_from(bytes.as_slice()) {
        return Ok(k);
    }
    signature::public_key_from_file(&bytes).ok_or_else(|| {
        InputError::new_err(format!(
            "{what}: not a public key (32 raw bytes, or a `wrist keygen` .pub file of {} bytes); got {} bytes",
            signature::PUBLIC_KEY_FILE_LEN,
            bytes.len()
        ))
    })
}

fn keys(list: Option<&Bound<'_, PyAny>>, what: &str) -> PyResult<Vec<PublicKey>> {
    let Some(list) = list else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for (i, k) in list.try_iter()?.enumerate() {
        out.push(key_bytes(&k?, &format!("{what}[{i}]"))?);
    }
    Ok(out)
}

/// A wrist policy: a blob, its arena and LeRobot's queues (`select_action` semantics).
///
/// `Policy(blob, trusted_keys=None, revoked_keys=None, min_counter=0, policy_id=None)`:
/// `blob` is a path (str or os.PathLike), the blob's bytes, or a `wrist.Blob` (shared, not
/// copied). With `trusted_keys` (a list of
/// 32-byte public keys, `.pub` files' bytes or their paths) the blob must be signed by one of
/// them, by none of `revoked_keys`, with a security counter ≥ `min_counter` and, if given, the
/// policy identity `policy_id`; otherwise `TrustError`, as `Policy::new_trusted` refuses.
#[pyclass(name = "Policy", module = "wrist")]
struct PyPolicy {
    e: Engine,
}

#[pymethods]
impl PyPolicy {
    #[new]
    #[pyo3(signature = (blob, trusted_keys=None, revoked_keys=None, min_counter=0, policy_id=None))]
    fn new(
        py: Python<'_>,
        blob: &Bound<'_, PyAny>,
        trusted_keys: Option<&Bound<'_, PyAny>>,
        revoked_keys: Option<&Bound<'_, PyAny>>,
        min_counter: u32,
        policy_id: Option<&str>,
    ) -> PyResult<Self> {
        let shared: Py<PyBlob> = match blob.cast::<PyBlob>() {
            Ok(b) => b.clone().unbind(),
            Err(_) => Py::new(py, PyBlob::from_bytes(&read_blob_arg(blob)?))?,
        };
        // SAFETY: the engine keeps `shared` for as long as its policy borrows the bytes.
        let bview = unsafe { shared.get().bytes_static() };
        let trusted = keys(trusted_keys, "trusted_keys")?;
        let revoked = keys(revoked_keys, "revoked_keys")?;
        let id = match policy_id {
            None => None,
            Some(s) => Some(signature::policy_id(s).ok_or_else(|| {
                InputError::new_err(format!(
                    "policy_id: at most {} bytes of UTF-8, got {:?}",
                    signature::POLICY_ID_LEN,
                    s
                ))
            })?),
        };
        if trusted_keys.is_none() && (revoked_keys.is_some() || min_counter > 0 || id.is_some()) {
            return Err(InputError::new_err(
                "revoked_keys, min_counter and policy_id need trusted_keys (an unsigned load checks no signature)",
            ));
        }
        let with_trust = trusted_keys.is_some();
        let e = detached(py, move || {
            let trust = Trust {
                keys: &trusted,
                revoked: &revoked,
                min_counter,
                policy_id: id,
            };
            Engine::new(shared, bview, with_trust.then_some(&trust))
        })?;
        Ok(PyPolicy { e })
    }

    /// Clears the queues (LeRobot's `reset`, at the start of an episode).
    fn reset(&mut self) {
        self.e.policy().reset();
    }

    /// Seeds the built-in noise generator (used when `noise` is not given).
    fn set_seed(&mut self, seed: u64) {
        self.e.policy().set_seed(seed);
        self.e.rng = NoiseRng::new(seed);
    }

    /// LeRobot's `select_action` on one observation: the next unnormalised action, float32
    /// `(action_dim,)`. `images`: one uint8 HWC frame per camera (an empty list for a policy
    /// without cameras); `state`: float32 `(state_dim,)`; `env_state`: float32
    /// `(env_state_dim,)` or None for a policy without one; `noise`: float32
    /// `(horizon, action_dim)` initial noise in the normalised space, used only if this call
    /// computes a chunk (`queued_actions == 0`), else the built-in generator's.
    #[pyo3(signature = (images, state, env_state=None, noise=None))]
    fn select_action<'py>(
        &mut self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        state: &Bound<'py, PyAny>,
        env_state: Option<&Bound<'py, PyAny>>,
        noise: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.read_obs(images, state, env_state, false)?;
        let with_noise = self.read_noise(noise)?;
        let e = &mut self.e;
        detached(py, || e.select(with_noise))?;
        Ok(PyArray1::from_slice(py, &self.e.action))
    }

    /// LeRobot's `predict_action_chunk` on one observation window, the queues untouched:
    /// float32 `(horizon, action_dim)`, unnormalised (`normalized=True`: as the model outputs
    /// it). `images`: one uint8 array `(n_obs_steps, H, W, 3)` per camera; `state`: float32
    /// `(n_obs_steps, state_dim)`; `env_state`: float32 `(n_obs_steps, env_state_dim)` or None;
    /// `noise`: float32 `(horizon, action_dim)`, or None for the built-in generator's.
    #[pyo3(signature = (images, state, env_state=None, noise=None, normalized=false))]
    fn predict_chunk<'py>(
        &mut self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        state: &Bound<'py, PyAny>,
        env_state: Option<&Bound<'py, PyAny>>,
        noise: Option<&Bound<'py, PyAny>>,
        normalized: bool,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.read_obs(images, state, env_state, true)?;
        if !self.read_noise(noise)? {
            let e = &mut self.e;
            e.rng.fill_normal(&mut e.noise);
        }
        let e = &mut self.e;
        detached(py, || e.predict(!normalized))?;
        let shape = [self.e.cfg.horizon as usize, self.e.cfg.action_dim as usize];
        PyArray1::from_slice(py, &self.e.chunk).reshape(shape)
    }

    /// Actions still queued (the next `select_action` computes a chunk when this is 0).
    #[getter]
    fn queued_actions(&self) -> usize {
        self.e.policy.as_ref().map_or(0, |p| p.queued_actions())
    }

    /// The blob's model config (`ModelConfig`), with its cameras and DDIM step count.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s =
            serde_json::to_string(&self.e.cfg).map_err(|e| WristError::new_err(e.to_string()))?;
        let d = py.import("json")?.call_method1("loads", (s,))?;
        let d = d.cast_into::<PyDict>()?;
        d.set_item("cameras", PyList::new(py, &self.e.cameras)?)?;
        d.set_item("ddim_steps", self.e.ddim_steps)?;
        Ok(d.into_any())
    }

    /// Arena bytes this policy uses (allocated once, when it was made).
    #[getter]
    fn arena_bytes(&self) -> usize {
        self.e.arena_bytes
    }
    /// Bytes of the blob.
    #[getter]
    fn blob_bytes(&self) -> usize {
        self.e.blob_len
    }
    /// `(key_id, security_counter, policy_id)` of the signature a trusted load verified, or None.
    #[getter]
    fn signer(&self) -> Option<(u64, u32, String)> {
        self.e.signer.clone()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.e.cfg.state_dim as usize
    }
    #[getter]
    fn env_state_dim(&self) -> usize {
        self.e.cfg.env_state_dim as usize
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.e.cfg.action_dim as usize
    }
    #[getter]
    fn horizon(&self) -> usize {
        self.e.cfg.horizon as usize
    }
    #[getter]
    fn n_obs_steps(&self) -> usize {
        self.e.cfg.n_obs_steps as usize
    }
    #[getter]
    fn n_action_steps(&self) -> usize {
        self.e.cfg.n_action_steps as usize
    }
    /// The cameras' feature keys, in the order `images` takes them.
    #[getter]
    fn cameras(&self) -> Vec<String> {
        self.e.cameras.clone()
    }
    /// `(H, W, 3)` of every camera frame; None for a policy without cameras.
    #[getter]
    fn image_shape(&self) -> Option<(usize, usize, usize)> {
        let c = &self.e.cfg;
        c.has_cameras()
            .then_some((c.image.height as usize, c.image.width as usize, 3))
    }

    fn __repr__(&self) -> String {
        let c = &self.e.cfg;
        format!(
            "wrist.Policy(cameras={}, state_dim={}, env_state_dim={}, action_dim={}, horizon={}, n_obs_steps={}, n_action_steps={}, ddim_steps={}, arena_bytes={})",
            c.n_cameras,
            c.state_dim,
            c.env_state_dim,
            c.action_dim,
            c.horizon,
            c.n_obs_steps,
            c.n_action_steps,
            self.e.ddim_steps,
            self.e.arena_bytes
        )
    }
}

impl PyPolicy {
    /// Copies one observation, or (`is_window`) a window of n_obs_steps, into the buffers.
    fn read_obs(
        &mut self,
        images: &Bound<'_, PyAny>,
        state: &Bound<'_, PyAny>,
        env_state: Option<&Bound<'_, PyAny>>,
        is_window: bool,
    ) -> PyResult<()> {
        let e = &mut self.e;
        let c = &e.cfg;
        let n_obs = if is_window { c.n_obs_steps as usize } else { 1 };
        let lead: Vec<usize> = if is_window { vec![n_obs] } else { vec![] };
        let nc = c.n_cameras as usize;
        let items = camera_items(images, nc, &e.cameras)?;
        let (h, w) = (c.image.height as usize, c.image.width as usize);
        let fb = c.image.frame_bytes();
        let mut shape = lead.clone();
        shape.extend([h, w, 3]);
        let mut tmp = vec![0u8; fb * n_obs];
        for (ci, im) in items.iter().enumerate() {
            read_u8(
                im,
                &format!("images[{ci}] ({})", e.cameras[ci]),
                &shape,
                &mut tmp,
            )?;
            for s in 0..n_obs {
                e.frames[s * nc + ci].copy_from_slice(&tmp[s * fb..(s + 1) * fb]);
            }
        }
        let sd = c.state_dim as usize;
        let mut shape = lead.clone();
        shape.push(sd);
        read_f32(state, "state", &shape, &mut e.state[..sd * n_obs])?;
        let ed = c.env_state_dim as usize;
        match (env_state, ed) {
            (None, 0) => {}
            (None, _) => {
                return Err(InputError::new_err(format!(
                    "env_state: this policy reads an environment state of {ed} values (observation.environment_state); none given"
                )))
            }
            (Some(v), 0) if v.is_none() => {}
            (Some(v), _) if v.is_none() && ed > 0 => {
                return Err(InputError::new_err(format!(
                    "env_state: this policy reads an environment state of {ed} values (observation.environment_state); None given"
                )))
            }
            (Some(_), 0) => {
                return Err(InputError::new_err(
                    "env_state: this policy has no environment state; pass None",
                ))
            }
            (Some(v), _) => {
                let mut shape = lead;
                shape.push(ed);
                read_f32(v, "env_state", &shape, &mut e.env[..ed * n_obs])?;
            }
        }
        Ok(())
    }

    /// Copies `noise` into the buffer; false when it is None.
    fn read_noise(&mut self, noise: Option<&Bound<'_, PyAny>>) -> PyResult<bool> {
        match noise {
            Some(n) if !n.is_none() => {
                let c = &self.e.cfg;
                let shape = [c.horizon as usize, c.action_dim as usize];
                read_f32(n, "noise", &shape, &mut self.e.noise)?;
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

/// Arena bytes a blob needs (after full validation), without making a policy.
#[pyfunction]
fn arena_bytes(blob: &Bound<'_, PyBytes>) -> PyResult<usize> {
    let b = blob.as_bytes();
    // the parse reads u32 fields in place: copy into aligned memory first
    let buf = Buf::zeroed(b.len());
    // SAFETY: the view ends with this function, before `buf` is dropped.
    let v = unsafe { buf.bytes_mut() };
    v.copy_from_slice(b);
    Policy::arena_bytes(v).map_err(py_err)
}

/// The kernel path the runtime runs on this machine (`portable`, `avx2`, `avx512`, `neon`).
#[pyfunction]
fn kernel_path() -> &'static str {
    wrist_runtime::kernels::path().name()
}

/// Kernel threads (the calling thread included) for every policy of this process; returns the
/// count in effect.
#[pyfunction]
fn set_threads(n: usize) -> usize {
    wrist_runtime::kernels::threads::set_threads(n)
}

#[pymodule]
fn _wrist(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<PyPolicy>()?;
    m.add_class::<PyBlob>()?;
    m.add_function(wrap_pyfunction!(arena_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(kernel_path, m)?)?;
    m.add_function(wrap_pyfunction!(set_threads, m)?)?;
    m.add("WristError", py.get_type::<WristError>())?;
    m.add("BlobError", py.get_type::<BlobError>())?;
    m.add("TrustError", py.get_type::<TrustError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
