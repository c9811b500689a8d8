//! numpy's `SeedSequence` → `PCG64` → `Generator` as gymnasium's `np_random(seed)` builds it,
//! with the two draws gym-pusht uses: `integers(lo, hi)` (buffered 32-bit Lemire) and
//! `uniform(lo, hi)`. Bit-exact with numpy 2.x (checked against `rng_vectors.json`).

const INIT_A: u32 = 0x43b0_d7e5;
const MULT_A: u32 = 0x931e_8875;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;
const POOL_SIZE: usize = 4;

/// numpy `SeedSequence(entropy)` (no spawn key), reduced to what `PCG64` needs.
#[derive(Clone, Debug)]
pub struct SeedSequence {
    pool: [u32; POOL_SIZE],
}

fn hashmix(value: u32, hash_const: &mut u32) -> u32 {
    let mut v = value ^ *hash_const;
    *hash_const = hash_const.wrapping_mul(MULT_A);
    v = v.wrapping_mul(*hash_const);
    v ^ (v >> XSHIFT)
}

fn mix(x: u32, y: u32) -> u32 {
    let r = MIX_MULT_L
        .wrapping_mul(x)
        .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
    r ^ (r >> XSHIFT)
}

impl SeedSequence {
    /// `SeedSequence(seed)` for a non-negative integer seed (numpy splits it into 32-bit words,
    /// least significant first; 0 gives one zero word).
    pub fn new(seed: u128) -> Self {
        let mut words: Vec<u32> = Vec::new();
        let mut s = seed;
        loop {
            words.push(s as u32);
            s >>= 32;
            if s == 0 {
                break;
            }
        }
        let mut pool = [0u32; POOL_SIZE];
        let mut hc = INIT_A;
        for (i, slot) in pool.iter_mut().enumerate() {
            *slot = hashmix(words.get(i).copied().unwrap_or(0), &mut hc);
        }
        for i_src in 0..POOL_SIZE {
            for i_dst in 0..POOL_SIZE {
                if i_src != i_dst {
                    let h = hashmix(pool[i_src], &mut hc);
                    pool[i_dst] = mix(pool[i_dst], h);
                }
            }
        }
        for &w in words.iter().skip(POOL_SIZE) {
            for slot in pool.iter_mut() {
                let h = hashmix(w, &mut hc);
                *slot = mix(*slot, h);
            }
        }
        SeedSequence { pool }
    }

    /// `generate_state(n, np.uint64)`.
    pub fn generate_state_u64(&self, n: usize) -> Vec<u64> {
        let mut hc = INIT_B;
        let mut w32 = Vec::with_capacity(2 * n);
        for i in 0..2 * n {
            let mut d = self.pool[i % POOL_SIZE] ^ hc;
            hc = hc.wrapping_mul(MULT_B);
            d = d.wrapping_mul(hc);
            d ^= d >> XSHIFT;
            w32.push(d);
        }
        (0..n)
            .map(|i| w32[2 * i] as u64 | ((w32[2 * i + 1] as u64) << 32))
            .collect()
    }
}

const PCG_MULT: u128 = 0x2360_ed05_1fc6_5da4_4385_df64_9fcc_f645;

/// numpy's `PCG64` (XSL-RR 128/64) with its persistent 32-bit half buffer.
#[derive(Clone, Debug)]
pub struct Pcg64 {
    pub state: u128,
    pub inc: u128,
    has_u32: bool,
    u32_buf: u32,
}

impl Pcg64 {
    /// `pcg64_set_seed(initstate, initseq)`.
    pub fn new(initstate: u128, initseq: u128) -> Self {
        let inc = (initseq << 1) | 1;
        let mut state: u128 = 0;
        state = state.wrapping_mul(PCG_MULT).wrapping_add(inc);
        state = state.wrapping_add(initstate);
        state = state.wrapping_mul(PCG_MULT).wrapping_add(inc);
        Pcg64 {
            state,
            inc,
            has_u32: false,
            u32_buf: 0,
        }
    }

    /// `PCG64(SeedSequence(seed))`.
    pub fn from_seed(seed: u128) -> Self {
        let w = SeedSequence::new(seed).generate_state_u64(4);
        Self::new(
            ((w[0] as u128) << 64) | w[1] as u128,
            ((w[2] as u128) << 64) | w[3] as u128,
        )
    }

    /// One raw 64-bit output (`random_raw`).
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
        let hi = (self.state >> 64) as u64;
        let lo = self.state as u64;
        (hi ^ lo).rotate_right((hi >> 58) as u32)
    }

    /// `next_uint32`: the low half of a fresh u64, then its high half.
    pub fn next_u32(&mut self) -> u32 {
        if self.has_u32 {
            self.has_u32 = false;
            return self.u32_buf;
        }
        let n = self.next_u64();
        self.has_u32 = true;
        self.u32_buf = (n >> 32) as u32;
        n as u32
    }

    /// `next_double`: 53 random bits of a fresh u64.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9007199254740992.0)
    }
}

/// numpy `Generator` draws used by gym-pusht.
#[derive(Clone, Debug)]
pub struct Generator {
    pub bitgen: Pcg64,
}

impl Generator {
    /// `np.random.Generator(PCG64(SeedSequence(seed)))`, i.e. gymnasium `np_random(seed)`.
    pub fn from_seed(seed: u128) -> Self {
        Generator {
            bitgen: Pcg64::from_seed(seed),
        }
    }

    /// `integers(lo, hi)` (hi exclusive, int64 result, range below 2³²): Lemire's method on
    /// buffered 32-bit draws.
    pub fn integers(&mut self, lo: i64, hi: i64) -> i64 {
        assert!(hi > lo && (hi - lo) as u64 <= u32::MAX as u64);
        let rng = (hi - lo - 1) as u32;
        if rng == 0 {
            return lo;
        }
        let rng_excl = rng as u64 + 1;
        let mut m = self.bitgen.next_u32() as u64 * rng_excl;
        let mut leftover = m & 0xFFFF_FFFF;
        if leftover < rng_excl {
            let threshold = (u32::MAX - rng) as u64 % rng_excl;
            while leftover < threshold {
                m = self.bitgen.next_u32() as u64 * rng_excl;
                leftover = m & 0xFFFF_FFFF;
            }
        }
        lo + (m >> 32) as i64
    }

    /// `uniform(lo, hi)` = lo + (hi − lo)·next_double.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.bitgen.next_f64()
    }
}
