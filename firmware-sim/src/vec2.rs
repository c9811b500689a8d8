//! A 2-vector with Chipmunk's exact operation order (`cpVect.h`), plus the C `fmin`/`fmax`
//! flavours Chipmunk uses (`a < b ? a : b`), so that every float operation happens in the same
//! order as in the reference and gives the same bits. No FMA: Rust does not contract by default.

/// A 2-vector of `f64` (Chipmunk's `cpVect` with `CP_USE_DOUBLES`).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct V2 {
    pub x: f64,
    pub y: f64,
}

/// Shorthand constructor.
#[inline]
pub const fn v2(x: f64, y: f64) -> V2 {
    V2 { x, y }
}

impl V2 {
    pub const ZERO: V2 = v2(0.0, 0.0);
    #[inline]
    pub fn plus(self, o: V2) -> V2 {
        v2(self.x + o.x, self.y + o.y)
    }
    #[inline]
    pub fn minus(self, o: V2) -> V2 {
        v2(self.x - o.x, self.y - o.y)
    }
    #[inline]
    pub fn negate(self) -> V2 {
        v2(-self.x, -self.y)
    }
    #[inline]
    pub fn scale(self, s: f64) -> V2 {
        v2(self.x * s, self.y * s)
    }
    #[inline]
    pub fn dot(self, o: V2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    #[inline]
    pub fn cross(self, o: V2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// `cpvperp`: (−y, x).
    #[inline]
    pub fn perp(self) -> V2 {
        v2(-self.y, self.x)
    }
    /// `cpvrperp`: (y, −x).
    #[inline]
    pub fn rperp(self) -> V2 {
        v2(self.y, -self.x)
    }
    #[inline]
    pub fn length_sq(self) -> f64 {
        self.dot(self)
    }
    #[inline]
    pub fn length(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// `cpvnormalize`: v · 1/(|v| + DBL_MIN).
    #[inline]
    pub fn normalize(self) -> V2 {
        self.scale(1.0 / (self.length() + f64::MIN_POSITIVE))
    }
    /// `cpvlerp`: a(1−t) + bt.
    #[inline]
    pub fn lerp(self, b: V2, t: f64) -> V2 {
        self.scale(1.0 - t).plus(b.scale(t))
    }
    /// `cpvrotate`: complex multiplication.
    #[inline]
    pub fn rotate(self, o: V2) -> V2 {
        v2(self.x * o.x - self.y * o.y, self.x * o.y + self.y * o.x)
    }
}

/// C `cpfmin`: `a < b ? a : b`.
#[inline]
pub fn fmin(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// C `cpfmax`: `a > b ? a : b`.
#[inline]
pub fn fmax(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// `cpfclamp(f, lo, hi)` = min(max(f, lo), hi).
#[inline]
pub fn fclamp(f: f64, lo: f64, hi: f64) -> f64 {
    fmin(fmax(f, lo), hi)
}

/// `cpfclamp01`.
#[inline]
pub fn fclamp01(f: f64) -> f64 {
    fmax(0.0, fmin(f, 1.0))
}

/// Chipmunk's rigid transform (`cpTransform`): x' = a·x + c·y + tx, y' = b·x + d·y + ty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
    pub tx: f64,
    pub ty: f64,
}

impl Transform {
    pub const IDENTITY: Transform = Transform {
        a: 1.0,
        b: 0.0,
        c: 0.0,
        d: 1.0,
        tx: 0.0,
        ty: 0.0,
    };

    /// The body transform `cpBody` keeps for CoG position `p`, angle `angle` and local CoG `cog`.
    pub fn for_body(p: V2, angle: f64, cog: V2) -> Transform {
        let rot = v2(angle.cos(), angle.sin());
        Transform {
            a: rot.x,
            b: rot.y,
            c: -rot.y,
            d: rot.x,
            tx: p.x - (cog.x * rot.x - cog.y * rot.y),
            ty: p.y - (cog.x * rot.y + cog.y * rot.x),
        }
    }

    #[inline]
    pub fn point(&self, p: V2) -> V2 {
        v2(
            self.a * p.x + self.c * p.y + self.tx,
            self.b * p.x + self.d * p.y + self.ty,
        )
    }

    #[inline]
    pub fn vect(&self, v: V2) -> V2 {
        v2(self.a * v.x + self.c * v.y, self.b * v.x + self.d * v.y)
    }
}
