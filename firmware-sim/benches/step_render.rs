//! One control step (10 substeps, contact-rich) + one 96×96 observation render.

use criterion::{criterion_group, criterion_main, Criterion};
use firmware_sim::render::{Frame512, OBS};
use firmware_sim::PushT;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut env = PushT::new();
    env.reset(Some(0));
    let mut frame = Frame512::new();
    let mut obs = [0u8; OBS * OBS * 3];
    // Push towards the block's CoG so that most steps are in contact.
    let mut k = 0u32;
    c.bench_function("step+render96", |b| {
        b.iter(|| {
            k += 1;
            if k.is_multiple_of(300) {
                env.reset(Some(k as u64));
            }
            let cog = env.body_state().block_cog_world;
            let info = env.step(black_box([cog.x, cog.y]));
            env.pixels(&mut frame, &mut obs);
            black_box((info, obs[0]))
        })
    });
    c.bench_function("step", |b| {
        b.iter(|| {
            let cog = env.body_state().block_cog_world;
            black_box(env.step(black_box([cog.x + 3.0, cog.y])))
        })
    });
    c.bench_function("render96", |b| {
        b.iter(|| {
            env.pixels(&mut frame, &mut obs);
            black_box(obs[0])
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
