//! Pictures of a run: the first episode as an animated GIF (512 render with the action target,
//! like gym-pusht's `render()`), and PNG plots (latency histogram, coverage over time), drawn
//! with a few primitives and a built-in 3×5 digit font (no font files needed).

use std::path::Path;

/// The scene's colours (render.rs) plus the marker red and the contact-dash blends' neighbours;
/// every pixel maps to its nearest palette entry.
const PALETTE: [[u8; 3]; 16] = [
    [255, 255, 255],
    [144, 238, 144],
    [119, 136, 153],
    [143, 163, 184],
    [65, 105, 225],
    [78, 126, 255],
    [211, 211, 211],
    [231, 76, 60],
    [255, 0, 0],
    [0, 0, 0],
    [200, 200, 200],
    [170, 190, 200],
    [240, 160, 150],
    [120, 200, 120],
    [100, 100, 100],
    [160, 180, 230],
];

fn nearest(c: &[u8]) -> u8 {
    let mut best = (u32::MAX, 0u8);
    for (i, p) in PALETTE.iter().enumerate() {
        let d: u32 = (0..3)
            .map(|k| (c[k] as i32 - p[k] as i32).pow(2) as u32)
            .sum();
        if d < best.0 {
            best = (d, i as u8);
        }
    }
    best.1
}

/// Writes RGB frames (w×h×3 each) as a looping GIF with `delay_cs` hundredths of a second per frame.
pub fn write_gif(
    path: &Path,
    frames: &[Vec<u8>],
    w: u16,
    h: u16,
    delay_cs: u16,
) -> anyhow::Result<()> {
    let f = std::fs::File::create(path)?;
    let pal: Vec<u8> = PALETTE.iter().flatten().copied().collect();
    let mut enc = gif::Encoder::new(f, w, h, &pal)?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let mut cache = std::collections::HashMap::new();
    for fr in frames {
        let idx: Vec<u8> = fr
            .chunks_exact(3)
            .map(|c| {
                *cache
                    .entry([c[0], c[1], c[2]])
                    .or_insert_with(|| nearest(c))
            })
            .collect();
        let mut frame = gif::Frame::from_indexed_pixels(w, h, idx, None);
        frame.delay = delay_cs;
        enc.write_frame(&frame)?;
    }
    Ok(())
}

/// An RGB canvas.
pub struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

const DIGITS: [[u8; 5]; 13] = [
    [0b111, 0b101, 0b101, 0b101, 0b111], // 0
    [0b010, 0b110, 0b010, 0b010, 0b111], // 1
    [0b111, 0b001, 0b111, 0b100, 0b111], // 2
    [0b111, 0b001, 0b111, 0b001, 0b111], // 3
    [0b101, 0b101, 0b111, 0b001, 0b001], // 4
    [0b111, 0b100, 0b111, 0b001, 0b111], // 5
    [0b111, 0b100, 0b111, 0b101, 0b111], // 6
    [0b111, 0b001, 0b010, 0b010, 0b010], // 7
    [0b111, 0b101, 0b111, 0b101, 0b111], // 8
    [0b111, 0b101, 0b111, 0b001, 0b111], // 9
    [0b000, 0b000, 0b000, 0b000, 0b010], // .
    [0b000, 0b000, 0b111, 0b000, 0b000], // -
    [0b000, 0b000, 0b000, 0b000, 0b000], // space
];

impl Canvas {
    /// A white canvas.
    pub fn new(w: usize, h: usize) -> Self {
        Canvas {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    /// Filled rectangle.
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.put(x, y, c);
            }
        }
    }
    /// Line (Bresenham).
    pub fn line(&mut self, mut x0: i64, mut y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        loop {
            self.put(x0, y0, c);
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }
    /// Digits, '.', '-' and spaces at scale 2.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            let g = match ch {
                '0'..='9' => DIGITS[ch as usize - '0' as usize],
                '.' => DIGITS[10],
                '-' => DIGITS[11],
                _ => DIGITS[12],
            };
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 1 {
                        let (px, py) = (x + (k as i64) * 8 + col * 2, y + row as i64 * 2);
                        self.rect(px, py, px + 1, py + 1, c);
                    }
                }
            }
        }
    }
    /// Writes the canvas as PNG.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let f = std::io::BufWriter::new(std::fs::File::create(path)?);
        let mut e = png::Encoder::new(f, self.w as u32, self.h as u32);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        e.write_header()?.write_image_data(&self.px)?;
        Ok(())
    }
}

const W: usize = 640;
const H: usize = 360;
const L: i64 = 60;
const R: i64 = W as i64 - 20;
const T: i64 = 20;
const B: i64 = H as i64 - 40;

fn axes(c: &mut Canvas, x_max: f64, y_max: f64) {
    let k = [60, 60, 60];
    c.line(L, B, R, B, k);
    c.line(L, T, L, B, k);
    for i in 0..=4 {
        let fx = L + (R - L) * i / 4;
        let fy = B - (B - T) * i / 4;
        c.line(fx, B, fx, B + 4, k);
        c.line(L - 4, fy, L, fy, k);
        c.text(fx - 12, B + 10, &fmt_tick(x_max * i as f64 / 4.0), k);
        c.text(4, fy - 5, &fmt_tick(y_max * i as f64 / 4.0), k);
    }
}

fn fmt_tick(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Histogram of millisecond samples (x: ms, y: count).
pub fn histogram_png(path: &Path, ms: &[f64]) -> anyhow::Result<()> {
    let mut c = Canvas::new(W, H);
    let max = ms.iter().cloned().fold(0.0, f64::max).max(1e-3);
    let bins = 40usize;
    let mut h = vec![0usize; bins];
    for &v in ms {
        h[((v / max * bins as f64) as usize).min(bins - 1)] += 1;
    }
    let top = *h.iter().max().unwrap_or(&1) as f64;
    axes(&mut c, max, top);
    for (i, &n) in h.iter().enumerate() {
        let x0 = L + (R - L) * i as i64 / bins as i64 + 1;
        let x1 = L + (R - L) * (i as i64 + 1) / bins as i64 - 1;
        let y = B - ((B - T) as f64 * n as f64 / top.max(1.0)) as i64;
        if n > 0 {
            c.rect(x0, y, x1, B - 1, [65, 105, 225]);
        }
    }
    c.save(path)
}

/// Coverage after each step, one line per episode (x: step, y: coverage 0..1).
pub fn coverage_png(path: &Path, episodes: &[Vec<f64>], max_steps: usize) -> anyhow::Result<()> {
    let mut c = Canvas::new(W, H);
    axes(&mut c, max_steps as f64, 1.0);
    let colours = [
        [231, 76, 60],
        [65, 105, 225],
        [34, 139, 34],
        [255, 140, 0],
        [128, 0, 128],
        [0, 128, 128],
    ];
    let y95 = B - ((B - T) as f64 * 0.95) as i64;
    c.line(L, y95, R, y95, [200, 200, 200]);
    for (e, cov) in episodes.iter().enumerate() {
        let col = colours[e % colours.len()];
        let mut prev: Option<(i64, i64)> = None;
        for (s, &v) in cov.iter().enumerate() {
            let x = L + ((R - L) as f64 * (s + 1) as f64 / max_steps as f64) as i64;
            let y = B - ((B - T) as f64 * v.clamp(0.0, 1.0)) as i64;
            if let Some((px, py)) = prev {
                c.line(px, py, x, y, col);
            }
            prev = Some((x, y));
        }
    }
    c.save(path)
}
