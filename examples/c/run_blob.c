/*
 * run_blob: loads a wrist policy blob through the C API and runs it on fixed inputs.
 *
 *   make -C examples/c            # builds target/release/libwrist_capi.a first
 *   examples/c/run_blob policy.blob
 *
 * Step s = 0..=n_action_steps feeds camera c's frame byte i = (i*31 + s*17 + c*7) % 251,
 * state[j] = 100 + 10*s + j and env_state[j] = 1 + 2*s + 0.25*j, with the chunk noise element
 * k = sinf(0.37*k) (the inputs of wrist_tests::firmware_actions for a one-camera model), and
 * prints each action's f32 bits in hex, one line per step:
 *
 *   action <s> <bits>...
 *
 * then the chunk wrist_predict_chunk gives for the window of steps 0..n_obs_steps-1, normalised
 * and unnormalised ("chunk normalized <bits>...", "chunk unnormalized <bits>..."), then one
 * call with a wrong state length and its error text ("bad input: ..."). WRIST_KERNEL_PATH =
 * portable | avx2 | avx512 | neon picks the kernels (default: the best this CPU has). Exits
 * non-zero with the error text on any failure.
 *
 * The example allocates (malloc/posix_memalign); the library never does: the policy object,
 * the arena and every output are the buffers passed to it.
 */
#define _POSIX_C_SOURCE 200112L
#include <inttypes.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wrist.h"

static void die(const char *what, wrist_status s, const char *text) {
    fprintf(stderr, "run_blob: %s: %s: %s\n", what, wrist_status_str(s), text);
    exit(1);
}

static void *aligned(size_t align, size_t len) {
    void *p = NULL;
    if (align < sizeof(void *)) align = sizeof(void *);
    if (len == 0) len = 1;
    /* a multiple of the alignment, as aligned_alloc wants */
    len = (len + align - 1) / align * align;
    if (posix_memalign(&p, align, len) != 0) {
        fprintf(stderr, "run_blob: out of memory (%zu bytes)\n", len);
        exit(1);
    }
    return p;
}

/* Reads a whole file into 64-byte-aligned memory (the blob must be 4-byte aligned). */
static uint8_t *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    long n;
    uint8_t *buf;
    if (!f || fseek(f, 0, SEEK_END) != 0 || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fprintf(stderr, "run_blob: cannot read %s\n", path);
        exit(1);
    }
    buf = aligned(64, (size_t)n);
    if (fread(buf, 1, (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "run_blob: short read of %s\n", path);
        exit(1);
    }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

static const char *path_name(wrist_kernel_path p) {
    switch (p) {
    case WRIST_KERNEL_PORTABLE: return "portable";
    case WRIST_KERNEL_AVX2: return "avx2";
    case WRIST_KERNEL_AVX512: return "avx512";
    case WRIST_KERNEL_NEON: return "neon";
    default: return "auto";
    }
}

static void print_bits(const char *prefix, const float *v, size_t n) {
    size_t i;
    fputs(prefix, stdout);
    for (i = 0; i < n; i++) {
        uint32_t b;
        memcpy(&b, &v[i], sizeof b);
        printf(" %08" PRIx32, b);
    }
    putchar('\n');
}

/* The inputs of step s: frames (n_cameras * frame_bytes), state, env_state. */
static void fill_step(const wrist_dims *d, size_t s, uint8_t *frames, float *state, float *env) {
    size_t c, i, j;
    for (c = 0; c < d->n_cameras; c++)
        for (i = 0; i < d->frame_bytes; i++)
            frames[c * d->frame_bytes + i] = (uint8_t)((i * 31 + s * 17 + c * 7) % 251);
    for (j = 0; j < d->state_dim; j++) state[j] = 100.0f + 10.0f * (float)s + (float)j;
    for (j = 0; j < d->env_state_dim; j++) env[j] = 1.0f + 2.0f * (float)s + 0.25f * (float)j;
}

int main(int argc, char **argv) {
    char err[512];
    const char *want = getenv("WRIST_KERNEL_PATH");
    size_t blob_len, arena_len, storage_len, s, c, k, n_obs;
    uint8_t *blob, *frames;
    void *storage, *arena;
    wrist_policy *p = NULL;
    wrist_dims d;
    wrist_status st;
    float *state, *env, *noise, *action, *chunk;
    const uint8_t **images;
    wrist_observation *window;
    uint8_t **wframes;
    float **wstate, **wenv;

    if (argc != 2) {
        fprintf(stderr, "usage: %s POLICY.blob\n", argv[0]);
        return 2;
    }
    if (want && *want) {
        int32_t path = strcmp(want, "portable") == 0 ? WRIST_KERNEL_PORTABLE
                     : strcmp(want, "avx2") == 0     ? WRIST_KERNEL_AVX2
                     : strcmp(want, "avx512") == 0   ? WRIST_KERNEL_AVX512
                     : strcmp(want, "neon") == 0     ? WRIST_KERNEL_NEON
                     : strcmp(want, "auto") == 0     ? WRIST_KERNEL_AUTO
                                                     : -1;
        st = wrist_set_kernel_path(path);
        if (st != WRIST_OK) die("WRIST_KERNEL_PATH", st, want);
    }
    printf("wrist %s, kernel path %s\n", wrist_version(), path_name(wrist_get_kernel_path()));

    blob = read_file(argv[1], &blob_len);
    st = wrist_arena_size(blob, blob_len, &arena_len, err, sizeof err);
    if (st != WRIST_OK) die("wrist_arena_size", st, err);
    storage_len = wrist_policy_storage_size();
    storage = aligned(wrist_policy_storage_align(), storage_len);
    arena = aligned(64, arena_len);
    st = wrist_policy_init(storage, storage_len, blob, blob_len, arena, arena_len, &p, err,
                           sizeof err);
    if (st != WRIST_OK) die("wrist_policy_init", st, err);
    st = wrist_policy_dims(p, &d);
    if (st != WRIST_OK) die("wrist_policy_dims", st, "");
    printf("dims state %zu env %zu action %zu cameras %zu frame %zux%zu horizon %zu obs %zu "
           "act %zu\n",
           d.state_dim, d.env_state_dim, d.action_dim, d.n_cameras, d.image_height,
           d.image_width, d.horizon, d.n_obs_steps, d.n_action_steps);

    /* one step's buffers (+1: no zero-size malloc) */
    frames = malloc(d.n_cameras * d.frame_bytes + 1);
    images = malloc((d.n_cameras + 1) * sizeof *images);
    state = malloc((d.state_dim + 1) * sizeof *state);
    env = malloc((d.env_state_dim + 1) * sizeof *env);
    noise = malloc((d.chunk_len + 1) * sizeof *noise);
    action = malloc((d.action_dim + 1) * sizeof *action);
    chunk = malloc((d.chunk_len + 1) * sizeof *chunk);
    if (!frames || !images || !state || !env || !noise || !action || !chunk) {
        fprintf(stderr, "run_blob: out of memory\n");
        return 1;
    }
    for (c = 0; c < d.n_cameras; c++) images[c] = frames + c * d.frame_bytes;
    for (k = 0; k < d.chunk_len; k++) noise[k] = sinf(0.37f * (float)k);
    print_bits("noise", noise, d.chunk_len);

    st = wrist_reset(p);
    if (st != WRIST_OK) die("wrist_reset", st, "");
    for (s = 0; s <= d.n_action_steps; s++) {
        char prefix[32];
        fill_step(&d, s, frames, state, env);
        st = wrist_select_action(p, images, d.n_cameras, d.frame_bytes, state, d.state_dim, env,
                                 d.env_state_dim, noise, d.chunk_len, action, d.action_dim);
        if (st != WRIST_OK) {
            wrist_policy_last_error(p, err, sizeof err);
            die("wrist_select_action", st, err);
        }
        snprintf(prefix, sizeof prefix, "action %zu", s);
        print_bits(prefix, action, d.action_dim);
    }

    /* predict_chunk on the window of steps 0..n_obs_steps-1 */
    n_obs = d.n_obs_steps;
    window = malloc(n_obs * sizeof *window);
    wframes = malloc(n_obs * sizeof *wframes);
    wstate = malloc(n_obs * sizeof *wstate);
    wenv = malloc(n_obs * sizeof *wenv);
    if (!window || !wframes || !wstate || !wenv) return 1;
    for (s = 0; s < n_obs; s++) {
        const uint8_t **ptrs = malloc((d.n_cameras + 1) * sizeof *ptrs);
        wframes[s] = malloc(d.n_cameras * d.frame_bytes + 1);
        wstate[s] = malloc((d.state_dim + 1) * sizeof(float));
        wenv[s] = malloc((d.env_state_dim + 1) * sizeof(float));
        if (!ptrs || !wframes[s] || !wstate[s] || !wenv[s]) return 1;
        fill_step(&d, s, wframes[s], wstate[s], wenv[s]);
        for (c = 0; c < d.n_cameras; c++) ptrs[c] = wframes[s] + c * d.frame_bytes;
        window[s].images = ptrs;
        window[s].n_images = d.n_cameras;
        window[s].image_len = d.frame_bytes;
        window[s].state = wstate[s];
        window[s].state_len = d.state_dim;
        window[s].env_state = wenv[s];
        window[s].env_len = d.env_state_dim;
    }
    for (k = 0; k < 2; k++) {
        st = wrist_predict_chunk(p, window, n_obs, noise, d.chunk_len, chunk, d.chunk_len, (int32_t)k);
        if (st != WRIST_OK) {
            wrist_policy_last_error(p, err, sizeof err);
            die("wrist_predict_chunk", st, err);
        }
        print_bits(k ? "chunk unnormalized" : "chunk normalized", chunk, d.chunk_len);
    }

    /* one bad input: a state one value too long (the buffer has room for it) */
    fill_step(&d, 0, frames, state, env);
    st = wrist_select_action(p, images, d.n_cameras, d.frame_bytes, state, d.state_dim + 1, env,
                             d.env_state_dim, noise, d.chunk_len, action, d.action_dim);
    wrist_policy_last_error(p, err, sizeof err);
    printf("bad input: %s: %s\n", wrist_status_str(st), err);
    if (st != WRIST_ERR_INPUT_SIZE) {
        fprintf(stderr, "run_blob: a wrong-length state was not refused as WRIST_ERR_INPUT_SIZE\n");
        return 1;
    }

    st = wrist_policy_fini(p);
    if (st != WRIST_OK) die("wrist_policy_fini", st, "");
    for (s = 0; s < n_obs; s++) {
        free((void *)window[s].images);
        free(wframes[s]);
        free(wstate[s]);
        free(wenv[s]);
    }
    free(window);
    free(wframes);
    free(wstate);
    free(wenv);
    free(frames);
    free((void *)images);
    free(state);
    free(env);
    free(noise);
    free(action);
    free(chunk);
    free(arena);
    free(storage);
    free(blob);
    return 0;
}
