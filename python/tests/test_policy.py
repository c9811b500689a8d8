"""The `wrist` Python module: fidelity to LeRobot, queue semantics, typed errors, trust."""

import threading

import numpy as np
import pytest

import wrist

# Measured 6.1e-5 px on the AVX2 path (the Rust golden test of the same case): the f32 blob
# reproduces LeRobot 0.7.1 to float rounding; 1e-3 px is the bound the plugin is held to.
ACTION_TOL_PX = 1e-3


def rollout(p, golden):
    """LeRobot's closed loop of the fixture, replayed through select_action with its noise."""
    steps = golden["obs.state"].shape[0]
    out = np.empty((steps, p.action_dim), np.float32)
    p.reset()
    k = 0
    for s in range(steps):
        noise = None
        if p.queued_actions == 0:
            noise = np.ascontiguousarray(golden["noise"][k])
            k += 1
        out[s] = p.select_action([], golden["obs.state"][s], golden["obs.env_state"][s], noise)
    return out, k


def test_select_action_reproduces_lerobot(state_blob, golden):
    p = wrist.Policy(state_blob)
    actions, chunks = rollout(p, golden)
    assert chunks == golden["noise"].shape[0]
    err = float(np.abs(actions - golden["expected.action"]).max())
    assert err <= ACTION_TOL_PX, f"{err} px"


def test_predict_chunk_reproduces_lerobot(state_blob, golden):
    p = wrist.Policy(state_blob)
    n = p.n_obs_steps
    for k, s in enumerate(range(0, golden["obs.state"].shape[0], p.n_action_steps)):
        idx = [max(s - n + 1 + i, 0) for i in range(n)]  # LeRobot's queue: the first obs repeated
        chunk = p.predict_chunk([], golden["obs.state"][idx], golden["obs.env_state"][idx], golden["noise"][k], normalized=True)
        assert chunk.shape == (p.horizon, p.action_dim) and chunk.dtype == np.float32
        err = float(np.abs(chunk - golden["expected.chunk"][k]).max())
        assert err <= 1e-5, f"chunk {k}: {err} (normalised)"
    # unnormalised rows are the actions select_action returns
    un = p.predict_chunk([], golden["obs.state"][[0, 0]], golden["obs.env_state"][[0, 0]], golden["noise"][0])
    err = float(np.abs(un[n - 1 : n - 1 + p.n_action_steps] - golden["expected.action"][: p.n_action_steps]).max())
    assert err <= ACTION_TOL_PX, err


def test_queues_follow_lerobot(state_blob, golden):
    p = wrist.Policy(state_blob)
    assert p.queued_actions == 0
    st, env = golden["obs.state"][0], golden["obs.env_state"][0]
    p.select_action([], st, env, golden["noise"][0])
    assert p.queued_actions == p.n_action_steps - 1
    for _ in range(p.n_action_steps - 1):
        p.select_action([], st, env)
    assert p.queued_actions == 0
    p.select_action([], st, env)
    p.reset()
    assert p.queued_actions == 0


def test_deterministic_and_seeded(state_blob, golden):
    a, _ = rollout(wrist.Policy(state_blob), golden)
    b, _ = rollout(wrist.Policy(state_blob), golden)
    assert np.array_equal(a, b)
    st, env = golden["obs.state"][0], golden["obs.env_state"][0]
    outs = []
    for seed in (7, 7, 8):
        p = wrist.Policy(state_blob)
        p.set_seed(seed)
        outs.append(p.select_action([], st, env))
    assert np.array_equal(outs[0], outs[1])
    assert not np.array_equal(outs[0], outs[2])


def test_metadata(state_blob):
    p = wrist.Policy(state_blob)
    c = p.config
    assert c["state_dim"] == 2 and c["env_state_dim"] == 16 and c["n_cameras"] == 0
    assert c["unet"]["down_dims"] == [64, 128, 256]
    assert c["ddim_steps"] == 10 and c["cameras"] == []
    assert (p.horizon, p.n_obs_steps, p.n_action_steps, p.action_dim) == (16, 2, 8, 2)
    assert p.image_shape is None
    assert p.arena_bytes == wrist.arena_bytes(state_blob.read_bytes()) > 0
    assert p.blob_bytes == state_blob.stat().st_size
    assert p.signer is None
    assert wrist.kernel_path() in ("portable", "avx2", "avx512", "neon")
    assert "state_dim=2" in repr(p)
    # bytes and paths load the same policy
    q = wrist.Policy(state_blob.read_bytes())
    assert q.config == c


def expect(exc, fn, *words):
    with pytest.raises(exc) as e:
        fn()
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    return e.value


def test_bad_inputs_are_typed_and_lose_nothing(state_blob, golden):
    p = wrist.Policy(state_blob)
    st, env = golden["obs.state"][0], golden["obs.env_state"][0]
    f64 = st.astype(np.float64)
    expect(wrist.InputError, lambda: p.select_action([], f64, env), "state", "float32", "(2,)", "float64")
    expect(wrist.InputError, lambda: p.select_action([], st[:1], env), "state", "(2,)", "(1,)")
    expect(wrist.InputError, lambda: p.select_action([], [1.0, 2.0], env), "state", "float32", "list")
    expect(wrist.InputError, lambda: p.select_action([], st, env[:15]), "env_state", "(16,)", "(15,)")
    expect(wrist.InputError, lambda: p.select_action([], st), "env_state", "16")
    expect(wrist.InputError, lambda: p.select_action([np.zeros((96, 96, 3), np.uint8)], st, env), "images", "0 frame")
    expect(wrist.InputError, lambda: p.select_action(None, st, env), "images")
    nan = st.copy()
    nan[1] = np.nan
    expect(wrist.InputError, lambda: p.select_action([], nan, env), "state", "NaN")
    inf = env.copy()
    inf[3] = np.inf
    expect(wrist.InputError, lambda: p.select_action([], st, inf), "environment state")
    expect(wrist.InputError, lambda: p.select_action([], st, env, np.zeros((16, 3), np.float32)), "noise", "(16, 2)")
    bad_noise = np.zeros((16, 2), np.float32)
    bad_noise[0, 0] = np.nan
    expect(wrist.InputError, lambda: p.select_action([], st, env, bad_noise), "noise")
    expect(wrist.InputError, lambda: p.predict_chunk([], st, env), "state", "(2, 2)")
    assert isinstance(wrist.InputError("x"), wrist.WristError)
    # nothing was queued by the refused calls: the policy acts as a fresh one
    assert p.queued_actions == 0
    got, _ = rollout(p, golden)
    want, _ = rollout(wrist.Policy(state_blob), golden)
    assert np.array_equal(got, want)


def test_non_contiguous_inputs_are_read_correctly(state_blob, golden):
    p = wrist.Policy(state_blob)
    st = golden["obs.state"][0]
    env = golden["obs.env_state"][0]
    wide = np.zeros((2, 32), np.float32)
    wide[0, ::2] = env  # a strided view
    a = p.select_action([], st, env, golden["noise"][0])
    p.reset()
    b = p.select_action([], st, wide[0, ::2], golden["noise"][0])
    assert np.array_equal(a, b)


def test_bad_blobs_are_refused(state_blob, work):
    b = state_blob.read_bytes()
    for n in (0, 3, 8, 36, 100, 1000, len(b) // 2, len(b) - 1):
        expect(wrist.BlobError, lambda n=n: wrist.Policy(b[:n]))
    flipped = bytearray(b)
    flipped[len(b) // 2] ^= 0x10
    expect(wrist.BlobError, lambda: wrist.Policy(bytes(flipped)), "checksum")
    expect(wrist.BlobError, lambda: wrist.Policy(b"WRISTPOL" + bytes(64)))
    expect(wrist.InputError, lambda: wrist.Policy(12), "a path, bytes or a wrist.Blob")
    with pytest.raises(OSError):
        wrist.Policy(work / "missing.blob")
    expect(wrist.BlobError, lambda: wrist.arena_bytes(b[:40]))


def test_trust(state_blob, signed_blob, keys):
    trusted_pub, other_pub = keys["trusted"][1], keys["other"][1]
    p = wrist.Policy(signed_blob, trusted_keys=[trusted_pub])
    key_id, counter, pid = p.signer
    assert counter == 5 and pid == "pusht-state" and key_id > 0
    # the key as bytes: the .pub file's, or its 32 raw bytes
    raw = trusted_pub.read_bytes()[-32:]
    assert wrist.Policy(signed_blob, trusted_keys=[raw]).signer == p.signer
    assert wrist.Policy(signed_blob, trusted_keys=[trusted_pub], min_counter=5, policy_id="pusht-state").signer == p.signer
    expect(wrist.TrustError, lambda: wrist.Policy(state_blob, trusted_keys=[trusted_pub]), "not signed")
    expect(wrist.TrustError, lambda: wrist.Policy(signed_blob, trusted_keys=[other_pub]), "trust")
    expect(wrist.TrustError, lambda: wrist.Policy(signed_blob, trusted_keys=[trusted_pub], revoked_keys=[trusted_pub]), "revoked")
    expect(wrist.TrustError, lambda: wrist.Policy(signed_blob, trusted_keys=[trusted_pub], min_counter=6), "counter")
    expect(wrist.TrustError, lambda: wrist.Policy(signed_blob, trusted_keys=[trusted_pub], policy_id="other"), "polic")
    tampered = bytearray(signed_blob.read_bytes())
    tampered[-1] ^= 1  # a byte of the signature
    expect(wrist.TrustError, lambda: wrist.Policy(bytes(tampered), trusted_keys=[trusted_pub]))
    expect(wrist.InputError, lambda: wrist.Policy(signed_blob, min_counter=1), "trusted_keys")
    expect(wrist.InputError, lambda: wrist.Policy(signed_blob, trusted_keys=[b"short"]), "public key")
    # an unsigned load of a signed blob works (no trust asked for)
    assert wrist.Policy(signed_blob).signer is None


def test_image_policy(image_blob):
    p = wrist.Policy(image_blob)
    assert p.cameras == ["observation.image"] and p.image_shape == (96, 96, 3)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (96, 96, 3), dtype=np.uint8)
    st = np.array([200.0, 300.0], np.float32)
    noise = rng.standard_normal((p.horizon, p.action_dim), dtype=np.float32)
    a = p.select_action([frame], st, None, noise)
    assert a.shape == (2,) and np.isfinite(a).all()
    # the same as the window API on the first step (the frame repeated, as LeRobot's queue)
    c = p.predict_chunk([np.stack([frame, frame])], np.stack([st, st]), None, noise)
    assert np.array_equal(c[p.n_obs_steps - 1], a)
    expect(wrist.InputError, lambda: p.select_action([frame[:95]], st), "images[0]", "(96, 96, 3)", "(95, 96, 3)")
    expect(wrist.InputError, lambda: p.select_action([frame.astype(np.float32)], st), "uint8", "float32")
    expect(wrist.InputError, lambda: p.select_action([], st), "1 frame")
    expect(wrist.InputError, lambda: p.select_action(frame, st), "list")
    expect(wrist.InputError, lambda: p.select_action([frame], st, np.zeros(16, np.float32)), "no environment state")
    chw = np.ascontiguousarray(frame.transpose(2, 0, 1))
    expect(wrist.InputError, lambda: p.select_action([chw], st), "HWC")


def test_threads_share_nothing(state_blob, golden):
    """Policies in several Python threads at once (the GIL is released while they compute)."""
    want, _ = rollout(wrist.Policy(state_blob), golden)
    results = [None] * 4
    errors = []

    def worker(i):
        try:
            results[i] = rollout(wrist.Policy(state_blob), golden)[0]
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    ts = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert not errors
    for r in results:
        assert np.array_equal(r, want)


def test_shared_blob(state_blob, golden):
    blob = wrist.Blob(state_blob)
    assert len(blob) == state_blob.stat().st_size and "bytes" in repr(blob)
    a, b = wrist.Policy(blob), wrist.Policy(blob)
    ra, _ = rollout(a, golden)
    rb, _ = rollout(b, golden)
    assert np.array_equal(ra, rb)
    del blob  # the policies keep the bytes alive
    rc, _ = rollout(a, golden)
    assert np.array_equal(ra, rc)
    expect(wrist.BlobError, lambda: wrist.Policy(wrist.Blob(b"WRISTPOL")))
