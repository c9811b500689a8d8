//! gym-pusht's `_draw` + `cv2.resize`, reproduced pixel for pixel: pygame 2.6.1's filled polygon,
//! midpoint filled circle, width-4 Bresenham line (with its clipping), float32 Wu anti-aliased line,
//! pymunk_override's fat segment (with the `abs()` shearing quirk), Python's half-to-even `round()`,
//! and OpenCV's fixed-point INTER_LINEAR 512→96 resize.

use crate::geom::{goal_transform, world_shapes, WALLS, WALL_RADIUS};
use crate::vec2::{Transform, V2};

/// Frame side.
pub const W: i32 = 512;
/// Observation side.
pub const OBS: usize = 96;

/// An RGB colour.
pub type Rgb = [u8; 3];
pub const WHITE: Rgb = [255, 255, 255];
pub const LIGHT_GREEN: Rgb = [144, 238, 144];
pub const BLOCK_OUTLINE: Rgb = [119, 136, 153];
pub const BLOCK_FILL: Rgb = [143, 163, 184];
pub const AGENT_OUTER: Rgb = [65, 105, 225];
pub const AGENT_INNER: Rgb = [78, 126, 255];
pub const WALL: Rgb = [211, 211, 211];
pub const CONTACT: Rgb = [231, 76, 60];

/// A 512×512 RGB frame, row-major HWC (as `np.transpose(pixels3d(surface), (1,0,2))`).
#[derive(Clone)]
pub struct Frame512 {
    pub px: Vec<u8>,
}

impl Default for Frame512 {
    fn default() -> Self {
        Self::new()
    }
}

impl Frame512 {
    pub fn new() -> Frame512 {
        Frame512 {
            px: vec![255; (W * W * 3) as usize],
        }
    }
    pub fn fill(&mut self, c: Rgb) {
        for p in self.px.chunks_exact_mut(3) {
            p.copy_from_slice(&c);
        }
    }
    #[inline]
    fn get(&self, x: i32, y: i32) -> Rgb {
        let i = ((y * W + x) * 3) as usize;
        [self.px[i], self.px[i + 1], self.px[i + 2]]
    }
    /// `set_at` with clipping.
    #[inline]
    fn set(&mut self, x: i32, y: i32, c: Rgb) {
        if !(0..W).contains(&x) || !(0..W).contains(&y) {
            return;
        }
        let i = ((y * W + x) * 3) as usize;
        self.px[i..i + 3].copy_from_slice(&c);
    }
    /// `drawhorzlineclipbounding`.
    fn hline(&mut self, x1: i32, y: i32, x2: i32, c: Rgb) {
        if !(0..W).contains(&y) {
            return;
        }
        let (mut a, mut b) = if x2 < x1 { (x2, x1) } else { (x1, x2) };
        a = a.max(0);
        b = b.min(W - 1);
        if b < 0 || a >= W {
            return;
        }
        let row = (y * W * 3) as usize;
        for x in a..=b {
            let i = row + (x * 3) as usize;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
}

/// A 96×96 RGB observation, row-major HWC.
pub type Obs96 = [u8; OBS * OBS * 3];

/// Python `round(x)` for a float: half to even.
#[inline]
pub fn py_round(x: f64) -> i32 {
    x.round_ties_even() as i32
}

/// `draw_fillpoly`.
pub fn fill_poly(f: &mut Frame512, xs: &[i32], ys: &[i32], c: Rgb) {
    let n = xs.len();
    let mut miny = ys[0] as f64;
    let mut maxy = ys[0] as f64;
    for &y in &ys[1..] {
        miny = miny.min(y as f64);
        maxy = maxy.max(y as f64);
    }
    if miny == maxy {
        let minx = *xs.iter().min().expect("points");
        let maxx = *xs.iter().max().expect("points");
        f.hline(minx, miny as i32, maxx, c);
        return;
    }
    let mut xi = [0i32; 8];
    let mut y = miny;
    while y <= maxy {
        let mut k = 0;
        for i in 0..n {
            let ip = if i > 0 { i - 1 } else { n - 1 };
            let (mut y1, mut y2) = (ys[ip] as f64, ys[i] as f64);
            let (x1, x2);
            if y1 < y2 {
                x1 = xs[ip] as f64;
                x2 = xs[i] as f64;
            } else if y1 > y2 {
                y2 = ys[ip] as f64;
                y1 = ys[i] as f64;
                x2 = xs[ip] as f64;
                x1 = xs[i] as f64;
            } else {
                continue;
            }
            if (y >= y1 && y < y2) || (y == maxy && y2 == maxy) {
                xi[k] = ((y - y1) * (x2 - x1) / (y2 - y1) + x1) as i32;
                k += 1;
            }
        }
        xi[..k].sort_unstable();
        let mut i = 0;
        while i + 1 < k {
            f.hline(xi[i], y as i32, xi[i + 1], c);
            i += 2;
        }
        y += 1.0;
    }
    for i in 0..n {
        let ip = if i > 0 { i - 1 } else { n - 1 };
        let y = ys[i] as f64;
        if miny < y && ys[ip] as f64 == y && y < maxy {
            f.hline(xs[i], y as i32, xs[ip], c);
        }
    }
}

/// `pygame.draw.circle(surface, color, center, radius)` filled (`draw_circle_filled`).
pub fn circle(f: &mut Frame512, x0: i32, y0: i32, radius: i32, c: Rgb) {
    if radius < 1 {
        return;
    }
    if x0 > W + radius || x0 < -radius || y0 > W + radius || y0 < -radius {
        return;
    }
    let mut fv = 1 - radius;
    let mut ddf_x = 0;
    let mut ddf_y = -2 * radius;
    let mut x = 0;
    let mut y = radius;
    while x < y {
        if fv >= 0 {
            y -= 1;
            ddf_y += 2;
            fv += ddf_y;
        }
        x += 1;
        ddf_x += 2;
        fv += ddf_x + 1;
        if fv >= 0 {
            f.hline(x0 - x, y0 + y - 1, x0 + x - 1, c);
            f.hline(x0 - x, y0 - y, x0 + x - 1, c);
        }
        f.hline(x0 - y, y0 + x - 1, x0 + y - 1, c);
        f.hline(x0 - y, y0 - x, x0 + y - 1, c);
    }
}

fn c_round_half_away(v: f64) -> i32 {
    (if v < 0.0 { v - 0.5 } else { v + 0.5 }) as i32
}

/// pygame `clip_line` (Liang–Barsky on the surface rectangle).
fn clip_line(x1: &mut i32, y1: &mut i32, x2: &mut i32, y2: &mut i32) -> bool {
    let p1 = *x1 - *x2;
    let p2 = -p1;
    let p3 = *y1 - *y2;
    let p4 = -p3;
    let q1 = *x1;
    let q2 = W - *x1;
    let q3 = *y1;
    let q4 = W - *y1;
    let old_x1 = *x1;
    let old_y1 = *y1;
    let mut nmax = 0.0f64;
    let mut pmin = 1.0f64;
    if (p1 == 0 && q1 < 0) || (p2 == 0 && q2 < 0) || (p3 == 0 && q3 < 0) || (p4 == 0 && q4 < 0) {
        return false;
    }
    if p1 != 0 {
        let r1 = q1 as f64 / p1 as f64;
        let r2 = q2 as f64 / p2 as f64;
        if p1 < 0 {
            if r1 > nmax {
                nmax = r1;
            }
            if r2 < pmin {
                pmin = r2;
            }
        } else {
            if r2 > nmax {
                nmax = r2;
            }
            if r1 < pmin {
                pmin = r1;
            }
        }
    }
    if p3 != 0 {
        let r1 = q3 as f64 / p3 as f64;
        let r2 = q4 as f64 / p4 as f64;
        if p3 < 0 {
            if r1 > nmax {
                nmax = r1;
            }
            if r2 < pmin {
                pmin = r2;
            }
        } else {
            if r2 > nmax {
                nmax = r2;
            }
            if r1 < pmin {
                pmin = r1;
            }
        }
    }
    if nmax > pmin {
        return false;
    }
    *x1 = old_x1 + c_round_half_away(p2 as f64 * nmax);
    *y1 = old_y1 + c_round_half_away(p4 as f64 * nmax);
    *x2 = old_x1 + c_round_half_away(p2 as f64 * pmin);
    *y2 = old_y1 + c_round_half_away(p4 as f64 * pmin);
    true
}

fn sign(x: i32, y: i32) -> i32 {
    if x > 0 {
        1
    } else if x < 0 {
        -1
    } else {
        y
    }
}

fn inside(x: i32, y: i32) -> bool {
    (0..W).contains(&x) && (0..W).contains(&y)
}

/// `draw_line_width` for width ≥ 2 (gym-pusht only uses 4). A line-for-line port: some of the
/// C loop's final increments are never read afterwards.
#[allow(unused_assignments)]
pub fn line_width(
    f: &mut Frame512,
    mut x1: i32,
    mut y1: i32,
    mut x2: i32,
    mut y2: i32,
    width: i32,
    c: Rgb,
) {
    let end_x = x2;
    let end_y = y2;
    let xinc = (x1 - x2).abs() <= (y1 - y2).abs();
    let dx = (x2 - x1).abs();
    let sx = if x1 < x2 { 1 } else { -1 };
    let dy = (y2 - y1).abs();
    let sy = if y1 < y2 { 1 } else { -1 };
    let mut err = (if dx > dy { dx } else { -dy }) / 2;
    if !clip_line(&mut x1, &mut y1, &mut x2, &mut y2) {
        return;
    }
    let (mut lt, mut rb) = if xinc {
        (x1 - (width - 1) / 2, x1 + width / 2)
    } else {
        (y1 - (width - 1) / 2, y1 + width / 2)
    };
    while sign(x1 - x2, sx) != sx || sign(y1 - y2, sy) != sy {
        if xinc {
            f.hline(lt, y1, rb, c);
        } else {
            for y in lt..=rb {
                f.set(x1, y, c);
            }
        }
        let e2 = err;
        if e2 > -dx {
            err -= dy;
            x1 += sx;
            if xinc {
                lt += sx;
                rb += sx;
            }
        }
        if e2 < dy {
            err += dx;
            y1 += sy;
            if !xinc {
                lt += sy;
                rb += sy;
            }
        }
    }
    if xinc {
        while y1 != end_y && (inside(lt, y1) || inside(rb, y1)) {
            f.hline(lt, y1, rb, c);
            let e2 = err;
            if e2 > -dx {
                err -= dy;
                x1 += sx;
                lt += sx;
                rb += sx;
            }
            if e2 < dy {
                err += dx;
                y1 += sy;
            }
        }
        f.hline(lt, y1, rb, c);
    } else {
        while x1 != end_x && (inside(x1, lt) || inside(x1, rb)) {
            for y in lt..=rb {
                f.set(x1, y, c);
            }
            let e2 = err;
            if e2 > -dx {
                err -= dy;
                x1 += sx;
            }
            if e2 < dy {
                err += dx;
                y1 += sy;
                lt += sy;
                rb += sy;
            }
        }
        for y in lt..=rb {
            f.set(x1, y, c);
        }
    }
}

/// `get_antialiased_color` (blend = 1) followed by `set_at`.
fn aa_pixel(f: &mut Frame512, x: i32, y: i32, c: Rgb, brightness: f32) {
    if !inside(x, y) {
        return;
    }
    let bg = f.get(x, y);
    let mut o = [0u8; 3];
    for k in 0..3 {
        let v = brightness * c[k] as f32 + (1.0 - brightness) * bg[k] as f32;
        o[k] = v as i32 as u8;
    }
    f.set(x, y, o);
}

/// `draw_aaline` (float32 Wu line, blend = 1, clip window widened by one pixel).
pub fn aaline(
    f: &mut Frame512,
    mut from_x: f32,
    mut from_y: f32,
    mut to_x: f32,
    mut to_y: f32,
    c: Rgb,
) {
    let mut dx = to_x - from_x;
    let mut dy = to_y - from_y;
    if (dx.abs() as f64) < 0.0001 && (dy.abs() as f64) < 0.0001 {
        let x = (from_x as f64 + 0.5).floor() as i32;
        let y = (from_y as f64 + 0.5).floor() as i32;
        aa_pixel(f, x, y, c, 1.0);
        return;
    }
    let mut clip_left = -1.0f32;
    let mut clip_right = clip_left + W as f32 + 1.0;
    let mut clip_top = -1.0f32;
    let mut clip_bottom = clip_top + W as f32 + 1.0;
    let steep = dx.abs() < dy.abs();
    if steep {
        core::mem::swap(&mut from_x, &mut from_y);
        core::mem::swap(&mut to_x, &mut to_y);
        core::mem::swap(&mut dx, &mut dy);
        core::mem::swap(&mut clip_left, &mut clip_top);
        core::mem::swap(&mut clip_right, &mut clip_bottom);
    }
    if dx < 0.0 {
        core::mem::swap(&mut from_x, &mut to_x);
        core::mem::swap(&mut from_y, &mut to_y);
        dx = -dx;
        dy = -dy;
    }
    if to_x <= clip_left || from_x >= clip_right {
        return;
    }
    let gradient = dy / dx;
    if from_x < clip_left {
        from_y += gradient * (clip_left - from_x);
        from_x = clip_left;
    }
    if to_x > clip_right {
        to_y += gradient * (clip_right - to_x);
        to_x = clip_right;
    }
    if gradient > 0.0 {
        if to_y <= clip_top || from_y >= clip_bottom {
            return;
        }
        if from_y < clip_top {
            from_x += (clip_top - from_y) / gradient;
            from_y = clip_top;
        }
        if to_y > clip_bottom {
            to_x += (clip_bottom - to_y) / gradient;
            to_y = clip_bottom;
        }
    } else {
        if from_y <= clip_top || to_y >= clip_bottom {
            return;
        }
        if to_y < clip_top {
            to_x += (clip_top - to_y) / gradient;
            to_y = clip_top;
        }
        if from_y > clip_bottom {
            from_x += (clip_bottom - from_y) / gradient;
            from_y = clip_bottom;
        }
    }
    from_y += 1.0;
    to_y += 1.0;

    let put = |f: &mut Frame512, x: i32, y: i32, b: f32| aa_pixel(f, x, y, c, b);

    let mut x_pixel_start = from_x as i32;
    let y_endpoint = from_y + gradient * (x_pixel_start as f32 - from_x);
    let mut intersect_y = y_endpoint;
    if to_x > clip_left + 1.0 {
        let x_gap = 1.0 + x_pixel_start as f32 - from_x;
        let mut brightness = y_endpoint - (y_endpoint as i32) as f32;
        let (mut x, mut y) = if steep {
            (y_endpoint as i32, x_pixel_start)
        } else {
            (x_pixel_start, y_endpoint as i32)
        };
        if ((y_endpoint as i32) as f32) < y_endpoint {
            put(f, x, y, brightness * x_gap);
        }
        if steep {
            x -= 1;
        } else {
            y -= 1;
        }
        brightness = 1.0 - brightness;
        put(f, x, y, brightness * x_gap);
        intersect_y += gradient;
        x_pixel_start += 1;
    }
    let x_pixel_end = to_x.ceil() as i32;
    if from_x < clip_right - 1.0 {
        let y_endpoint = to_y + gradient * (x_pixel_end as f32 - to_x);
        let x_gap = 1.0 - x_pixel_end as f32 + to_x;
        let mut brightness = y_endpoint - (y_endpoint as i32) as f32;
        let (mut x, mut y) = if steep {
            (y_endpoint as i32, x_pixel_end)
        } else {
            (x_pixel_end, y_endpoint as i32)
        };
        if ((y_endpoint as i32) as f32) < y_endpoint {
            put(f, x, y, brightness * x_gap);
        }
        if steep {
            x -= 1;
        } else {
            y -= 1;
        }
        brightness = 1.0 - brightness;
        put(f, x, y, brightness * x_gap);
    }
    let mut x = x_pixel_start;
    while x < x_pixel_end {
        let y = intersect_y as i32;
        let brightness = 1.0 - intersect_y + y as f32;
        if steep {
            put(f, y - 1, x, brightness);
            if (y as f32) < intersect_y {
                put(f, y, x, 1.0 - brightness);
            }
        } else {
            put(f, x, y - 1, brightness);
            if (y as f32) < intersect_y {
                put(f, x, y, 1.0 - brightness);
            }
        }
        intersect_y += gradient;
        x += 1;
    }
}

/// pymunk_override `draw_fat_segment` (radius 2 ⇒ a width-4 line, a sheared quad, two discs).
pub fn fat_segment(f: &mut Frame512, a: V2, b: V2, radius: f64, c: Rgb) {
    let p1 = (py_round(a.x), py_round(a.y));
    let p2 = (py_round(b.x), py_round(b.y));
    let r = py_round(radius * 2.0).max(1);
    line_width(f, p1.0, p1.1, p2.0, p2.1, r, c);
    if r > 2 {
        let o0 = (p2.1 - p1.1).abs();
        let o1 = (p2.0 - p1.0).abs();
        if o0 == 0 && o1 == 0 {
            return;
        }
        let scale = radius / ((o0 * o0 + o1 * o1) as f64).sqrt();
        let o0 = py_round(o0 as f64 * scale);
        let o1 = py_round(o1 as f64 * scale);
        let xs = [p1.0 - o0, p1.0 + o0, p2.0 + o0, p2.0 - o0];
        let ys = [p1.1 - o1, p1.1 + o1, p2.1 + o1, p2.1 - o1];
        fill_poly(f, &xs, &ys, c);
        let rr = py_round(radius);
        circle(f, p1.0, p1.1, rr, c);
        circle(f, p2.0, p2.1, rr, c);
    }
}

/// pymunk_override `draw_polygon`: filled in the light colour, then each edge as a fat segment.
fn block_polygon(f: &mut Frame512, verts: &[V2; 4]) {
    let mut xs = [0i32; 5];
    let mut ys = [0i32; 5];
    for i in 0..4 {
        xs[i] = py_round(verts[i].x);
        ys[i] = py_round(verts[i].y);
    }
    xs[4] = xs[0];
    ys[4] = ys[0];
    fill_poly(f, &xs, &ys, BLOCK_FILL);
    for i in 0..4 {
        fat_segment(f, verts[i], verts[(i + 1) % 4], 2.0, BLOCK_OUTLINE);
    }
}

/// `_draw()`: the full 512×512 scene. `segments` are the contact dashes (a.x, a.y, b.x, b.y) in
/// solver order, as `cpSpaceDebugDraw` hands them to `draw_segment`.
pub fn draw_scene(f: &mut Frame512, agent_pos: V2, block: &Transform, segments: &[[f64; 4]]) {
    static BACKGROUND: std::sync::OnceLock<Frame512> = std::sync::OnceLock::new();
    let bg = BACKGROUND.get_or_init(|| {
        let mut b = Frame512::new();
        draw_background(&mut b);
        b
    });
    f.px.copy_from_slice(&bg.px);
    for s in world_shapes(block).iter() {
        block_polygon(f, s);
    }
    let (ax, ay) = (py_round(agent_pos.x), py_round(agent_pos.y));
    circle(f, ax, ay, 15, AGENT_OUTER);
    circle(f, ax, ay, 11, AGENT_INNER);
    // The walls are drawn over everything but the dashes in one constant colour, so their pixel
    // set is constant: it is drawn once and then blitted as row spans.
    static WALL_SPANS: std::sync::OnceLock<Vec<(i32, i32, i32)>> = std::sync::OnceLock::new();
    let spans = WALL_SPANS.get_or_init(|| {
        let mut m = Frame512::new();
        m.fill([0, 0, 0]);
        for (a, b) in WALLS.iter() {
            fat_segment(&mut m, *a, *b, WALL_RADIUS, WALL);
        }
        let mut out = Vec::new();
        for y in 0..W {
            let mut x = 0;
            while x < W {
                if m.get(x, y) == WALL {
                    let x0 = x;
                    while x < W && m.get(x, y) == WALL {
                        x += 1;
                    }
                    out.push((y, x0, x - 1));
                } else {
                    x += 1;
                }
            }
        }
        out
    });
    for &(y, x0, x1) in spans {
        f.hline(x0, y, x1, WALL);
    }
    for s in segments {
        let (x1, y1) = (py_round(s[0]) as f32, py_round(s[1]) as f32);
        let (x2, y2) = (py_round(s[2]) as f32, py_round(s[3]) as f32);
        aaline(f, x1, y1, x2, y2, CONTACT);
    }
}

/// The part of the scene that never changes and is drawn first: white fill and the goal T.
fn draw_background(f: &mut Frame512) {
    f.fill(WHITE);
    for g in world_shapes(&goal_transform()).iter() {
        let mut xs = [0i32; 5];
        let mut ys = [0i32; 5];
        for i in 0..4 {
            xs[i] = py_round(g[i].x);
            ys[i] = py_round(g[i].y);
        }
        xs[4] = xs[0];
        ys[4] = ys[0];
        fill_poly(f, &xs, &ys, LIGHT_GREEN);
    }
}

/// OpenCV's INTER_LINEAR taps for 512→96: (source index, w0, w1), fixed point /2048.
fn taps() -> [(usize, i32, i32); OBS] {
    let mut t = [(0usize, 0i32, 0i32); OBS];
    let scale = 512.0f64 / 96.0;
    for (d, slot) in t.iter_mut().enumerate() {
        let fx = ((d as f64 + 0.5) * scale - 0.5) as f32;
        let s = fx.floor();
        let fr = fx - s;
        let w0 = ((1.0f32 - fr) * 2048.0).round_ties_even() as i32;
        let w1 = (fr * 2048.0).round_ties_even() as i32;
        *slot = (s as usize, w0, w1);
    }
    t
}

/// `cv2.resize(img, (96, 96))` with INTER_LINEAR on uint8 (fixed-point, bit-exact).
pub fn resize_96(f: &Frame512, out: &mut Obs96) {
    static TAPS: std::sync::OnceLock<[(usize, i32, i32); OBS]> = std::sync::OnceLock::new();
    let t = TAPS.get_or_init(taps);
    let mut hrow = [[0i32; OBS * 3]; 2];
    for (dy, &(sy, wy0, wy1)) in t.iter().enumerate() {
        for (k, row) in hrow.iter_mut().enumerate() {
            let src = &f.px[((sy + k) * 512 * 3)..((sy + k + 1) * 512 * 3)];
            for (dx, &(sx, w0, w1)) in t.iter().enumerate() {
                for ch in 0..3 {
                    row[dx * 3 + ch] =
                        src[sx * 3 + ch] as i32 * w0 + src[(sx + 1) * 3 + ch] as i32 * w1;
                }
            }
        }
        let o = &mut out[dy * OBS * 3..(dy + 1) * OBS * 3];
        for i in 0..OBS * 3 {
            let v =
                (((wy0 * (hrow[0][i] >> 4)) >> 16) + ((wy1 * (hrow[1][i] >> 4)) >> 16) + 2) >> 2;
            o[i] = v.clamp(0, 255) as u8;
        }
    }
}

/// Half side of the pusher-centred window: 192×192 canvas pixels, 2× down to 96×96.
pub const PUSHER_HALF: i32 = 96;

/// The pusher-centred view (a wrist-camera analogue): the 192×192 window of the canvas centred
/// on the agent, `round(agent)` with Python's half-to-even, the canvas extended by replicating
/// its border where the window leaves it (`cv2.copyMakeBorder(…, BORDER_REPLICATE)`), shrunk
/// to 96×96 by OpenCV's INTER_AREA at the exact factor 2: `(a + b + c + d + 2) >> 2` of each
/// 2×2 block. It is what the golden generator's `--cameras` renders for its second camera.
pub fn pusher_view_96(f: &Frame512, agent: V2, out: &mut Obs96) {
    let (cx, cy) = (py_round(agent.x), py_round(agent.y));
    let px = |x: i32, y: i32, ch: usize| -> u32 {
        let (x, y) = (x.clamp(0, W - 1), y.clamp(0, W - 1));
        f.px[((y * W + x) * 3) as usize + ch] as u32
    };
    for oy in 0..OBS as i32 {
        for ox in 0..OBS as i32 {
            let (x0, y0) = (cx - PUSHER_HALF + 2 * ox, cy - PUSHER_HALF + 2 * oy);
            for ch in 0..3 {
                let s = px(x0, y0, ch)
                    + px(x0 + 1, y0, ch)
                    + px(x0, y0 + 1, ch)
                    + px(x0 + 1, y0 + 1, ch);
                out[((oy as usize * OBS) + ox as usize) * 3 + ch] = ((s + 2) >> 2) as u8;
            }
        }
    }
}
