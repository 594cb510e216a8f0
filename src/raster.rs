//! Composite stage: draws prepared sprites into a strip of columns, front to back.
//!
//! Input: one screen column of a strip's buffer (top row first, its pixels a stride apart,
//! premultiplied sRGB-encoded RGBA in f32), a sprite's billboard, view and shader. Output:
//! the sprite's texels composited *under* what is already there (front to back), skipping
//! transparent runs through the per-column spans and, optionally, pixels that are already
//! opaque (found 64 rows at a time from the column's opaque bits, `rowbits`).

use crate::asset::{Span, View};
use crate::background::OPAQUE;
use crate::camera::Projection;
use crate::color::{encode_fast, srgb8_to_linear_table, unpack_texel};
use crate::cull::Billboard;
use crate::num::floor_index;
use crate::rowbits;
use crate::shade::{set_rgb, texel_of, Lanes, Lanes3, Shader, BLOCKS, LANES};
use glam::Vec4;

/// What a sprite needs to be drawn: its billboard and the view it shows.
pub struct DrawSprite<'a> {
    pub billboard: Billboard,
    pub view: &'a View,
}

/// How screen column `x` samples a sprite's view: the view column, the screen rows
/// `[first, end)` whose centres fall on the column's span, and the texel row of each. The
/// compositor and the occlusion record both use it, so that they agree to the bit.
#[derive(Clone, Copy, Debug)]
pub struct ColumnMap {
    /// The view column.
    pub c: usize,
    pub first: usize,
    pub end: usize,
    /// Texel row coordinate at row `first`, and its step per row down.
    r0: f32,
    dr: f32,
    /// The span's rows.
    lo: usize,
    hi: usize,
}

impl ColumnMap {
    /// The map of column `x` of a frame `h` rows high, or `None` when the column shows none
    /// of the view. With `spans` false, the map covers every row of the view column, its
    /// transparent rows too (the cost of drawing without the spans, to measure them).
    #[inline(always)]
    pub fn new(
        proj: &Projection,
        billboard: &Billboard,
        view: &View,
        x: u32,
        h: usize,
        spans: bool,
    ) -> Option<ColumnMap> {
        let hit = billboard.hit(proj, x)?;
        let c = ((hit.u * view.width as f64) as usize).min(view.width - 1);
        let span = if spans { view.spans[c]? } else { Span { y1: 0, y2: view.height.checked_sub(1)? as u32 } };
        let px_h = hit.y_bottom - hit.y_top;
        if !(px_h > 0.0) {
            return None;
        }
        // Two divisions that do not wait for each other.
        let rows_per_px = view.height as f64 / px_h;
        let px_per_row = px_h / view.height as f64;
        // Screen rows whose centre falls on the span's texel rows y1..=y2.
        let y_lo = hit.y_bottom - (span.y2 + 1) as f64 * px_per_row;
        let y_hi = hit.y_bottom - span.y1 as f64 * px_per_row;
        let first = (y_lo - 0.5).ceil().max(0.0);
        let end = (y_hi - 0.5).ceil().min(h as f64);
        if !(first < end) {
            return None;
        }
        // Texel row of screen row i: (y_bottom − (i + ½))·rows_per_px, in f32 relative to the
        // first row (the offsets stay small, so f32 is exact enough).
        let r0 = ((hit.y_bottom - (first + 0.5)) * rows_per_px) as f32;
        let (lo, hi) = (span.y1 as usize, span.y2 as usize);
        Some(ColumnMap { c, first: first as usize, end: end as usize, r0, dr: rows_per_px as f32, lo, hi })
    }

    /// The texel row that row `first + k` samples: non-increasing in `k`.
    #[inline]
    pub fn texel_row_at(&self, k: usize) -> usize {
        // k through u32: one instruction (usize takes several); the floor in float
        // operations (`num`), the same value as the saturating cast.
        (floor_index(self.r0 - k as u32 as f32 * self.dr, self.hi as f32) as usize).max(self.lo)
    }

    /// `texel_row_at(k0 + i)` for each `i` of `out`, in one plain loop that vectorises (the
    /// same operations a lane; k through i32, whose conversion is one vector instruction and
    /// gives the same float as u32's for any row). `k0` may be negative: rows above `first`
    /// get the formula's value, clamped to the span (not used by the compositor).
    #[inline(always)]
    pub fn texel_rows(&self, k0: i32, out: &mut [u32]) {
        let (r0, dr, hi, lo) = (self.r0, self.dr, self.hi as f32, self.lo as u32);
        for (i, o) in out.iter_mut().enumerate() {
            *o = floor_index(r0 - (k0 + i as i32) as f32 * dr, hi).max(lo);
        }
    }

    /// The rows `[a, b)` of `[first, end)` whose texel rows lie in `lo..=hi` (a run: the
    /// texel row only falls down the column), found by bisection.
    pub fn rows_sampling(&self, lo: usize, hi: usize) -> (usize, usize) {
        let n = self.end - self.first;
        // The first k whose texel row is at most hi, and the first whose is below lo.
        let a = partition(n, |k| self.texel_row_at(k) > hi);
        let b = partition(n, |k| self.texel_row_at(k) >= lo);
        (self.first + a, self.first + b.max(a))
    }
}

/// Rows a window of a column holds: one word of its opaque bits (`rowbits`).
const WINDOW: usize = 64;

/// The pixels of one window of a column (rows `64·w ..`) to shade and composite: their rows
/// in the window, texel rows, texels and shaded colours, the last two by component (one
/// chunk of the shaders' planes: a window is one chunk), and the encoded colours as pixels
/// (four lanes, for the compositing). Fixed arrays, indexed `% WINDOW`:
/// a window gathers at most `WINDOW` pixels, and the index then needs no bounds check.
struct Window {
    texrows: [u32; WINDOW],
    at: [u32; WINDOW],
    rows: [u32; WINDOW],
    /// The gathered texels as packed (`gather_avx2`'s, before they are decoded).
    packed: [u32; WINDOW],
    texels: Lanes<4>,
    rgb: Lanes3,
    /// The encoded colours as the pixels composite them: (r, g, b, 1).
    encoded: [[f32; 4]; WINDOW],
    /// The composited pixels' alphas.
    alpha: [f32; WINDOW],
}

impl Default for Window {
    fn default() -> Self {
        Window {
            texrows: [0; WINDOW],
            at: [0; WINDOW],
            rows: [0; WINDOW],
            packed: [0; WINDOW],
            texels: [[[0.0; LANES]; BLOCKS]; 4],
            rgb: [[[0.0; LANES]; BLOCKS]; 3],
            encoded: [[0.0; 4]; WINDOW],
            alpha: [0.0; WINDOW],
        }
    }
}

impl Window {
    /// Gathers the rows of `open` (bits of the window's rows, run by run) whose texels are
    /// covered (texel row of window row `i`: `self.texrows[i]`); returns how many. Not
    /// inlined: scalar code that needs no AVX2, and in a function of its own its loop keeps
    /// its count and tables in registers (inlined into the column's code, the count went to
    /// the stack and back and the alpha table's address was reloaded for every texel).
    #[inline(never)]
    fn gather(&mut self, mut open: u64, column: &[u32], decode: &[f32; 256]) -> usize {
        let mut m = 0;
        while open != 0 {
            // The run of open rows [a, b) from the lowest open one.
            let a = open.trailing_zeros() as usize;
            let b = a + (!(open >> a)).trailing_zeros() as usize;
            open &= u64::MAX.checked_shl(b as u32).unwrap_or(0);
            for i in a..b {
                let r = self.texrows[i % WINDOW];
                let packed = column[r as usize];
                if packed >> 24 != 0 {
                    let k = m % WINDOW;
                    (self.at[k], self.rows[k]) = (i as u32, r);
                    let texel = unpack_texel(decode, packed);
                    for (plane, v) in self.texels.iter_mut().zip(texel) {
                        plane.as_flattened_mut()[k] = v;
                    }
                    m += 1;
                }
            }
        }
        m
    }

    /// `gather` eight rows at a time, in AVX2 (the same rows, texel rows and texels, in
    /// the same order: tested). Each eight rows' texels are loaded by one gather, the covered
    /// open ones packed to the front of the lanes by one permutation (`LEFT_PACK`, from the
    /// mask of the rows kept) and stored after those kept so far; the kept texels are then
    /// decoded by the tables, one load a component. The scalar loop's test and branch a row,
    /// mispredicted at the edges of a silhouette, are gone.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn gather_avx2(&mut self, open: u64, column: &[u32], decode: &[f32; 256]) -> usize {
        use std::arch::x86_64::*;
        // The gathers' indices are i32 and clamped to the column's last texel: a column they
        // cannot address (none is, in a view) takes the scalar loop.
        if column.is_empty() || column.len() > i32::MAX as usize {
            return self.gather(open, column, decode);
        }
        // Every index the gathers use is clamped to the column (it already is: texel rows
        // lie in the span), so that each load stays inside it whatever the rows.
        let last = _mm256_set1_epi32((column.len() - 1) as i32);
        let (zero, step) = (_mm256_setzero_si256(), _mm256_set1_epi32(8));
        let mut row = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut m = 0;
        for c in 0..WINDOW / LANES {
            let bits = (open >> (LANES * c)) as u8;
            if bits != 0 {
                // Safety: the loads read eight u32 of `texrows` at 8c, inside it (8c + 8 ≤ 64);
                // the gather's indices are at most `column.len() − 1` (clamped above; the
                // length fits an i32), so it reads only inside `column`.
                let (r, texel) = unsafe {
                    let r = _mm256_loadu_si256(self.texrows.as_ptr().add(LANES * c).cast());
                    let r = _mm256_min_epu32(r, last);
                    (r, _mm256_i32gather_epi32::<4>(column.as_ptr().cast(), r))
                };
                // Rows kept: open, and their texel's alpha byte not 0.
                let clear = _mm256_cmpeq_epi32(_mm256_srli_epi32::<24>(texel), zero);
                let kept = bits & !(_mm256_movemask_ps(_mm256_castsi256_ps(clear)) as u8);
                let perm = lanes_i32(&LEFT_PACK[kept as usize]);
                // Safety: the stores write eight u32 or f32 at m, and m ≤ 8c (at most eight rows
                // were kept from each earlier eight), so m + 8 ≤ 64: inside each array (the
                // alpha plane, flattened, is 64 floats too).
                unsafe {
                    let store = |a: &mut [u32; WINDOW], v| _mm256_storeu_si256(a.as_mut_ptr().add(m).cast(), v);
                    store(&mut self.at, _mm256_permutevar8x32_epi32(row, perm));
                    store(&mut self.rows, _mm256_permutevar8x32_epi32(r, perm));
                    let texel = _mm256_permutevar8x32_epi32(texel, perm);
                    store(&mut self.packed, texel);
                    // Their alphas at once: byte / 255, the division `unpack_texel`'s table
                    // holds (an integer below 2²⁴ converts exactly; the quotient is rounded
                    // the same way).
                    let alpha =
                        _mm256_div_ps(_mm256_cvtepi32_ps(_mm256_srli_epi32::<24>(texel)), _mm256_set1_ps(255.0));
                    _mm256_storeu_ps(self.texels[3].as_flattened_mut().as_mut_ptr().add(m), alpha);
                }
                m += kept.count_ones() as usize;
            }
            row = _mm256_add_epi32(row, step);
        }
        // The kept texels' colours decoded by the table, one load a component (gathers from
        // the table were slower on an EPYC: microcoded).
        for k in 0..m {
            let texel = unpack_texel(decode, self.packed[k % WINDOW]);
            for (plane, v) in self.texels[..3].iter_mut().zip(texel) {
                plane.as_flattened_mut()[k % WINDOW] = v;
            }
        }
        m
    }

    /// Composites the `m` shaded pixels under column `accum` (row `y` at `accum[y *
    /// stride]`) from row `y0`; returns the bits of the window's rows that became opaque.
    #[inline(always)]
    fn composite(&mut self, m: usize, (accum, stride): (&mut [[f32; 4]], usize), y0: usize) -> u64 {
        let a = self.texels[3].as_flattened();
        let pixels = self.at[..m].iter().zip(&self.encoded).zip(a);
        // The window's rows from its first (the window's row y0, kept on the stack, was
        // loaded and added again for every pixel).
        let window = &mut accum[y0 * stride..];
        for (((&i, colour), &a), alpha) in pixels.zip(&mut self.alpha) {
            *alpha = under_pixel(&mut window[i as usize * stride], Vec4::from_array(*colour), a);
        }
        self.opaque_bits(m)
    }

    /// The bits of the first `m` pixels now opaque (by their alphas in `self.alpha`), in a
    /// loop of their own, which vectorises (an OR of integers: the same word in any order; in
    /// the compositing loop, they took six instructions a pixel).
    #[inline(always)]
    fn opaque_bits(&self, m: usize) -> u64 {
        let opaque = |(&i, &a): (&u32, &f32)| ((a >= OPAQUE) as u64) << (i % 64);
        self.at[..m].iter().zip(&self.alpha[..m]).map(opaque).fold(0, |bits, bit| bits | bit)
    }
}

/// Composites `colour` (r, g, b, 1) of alpha `a` under pixel `px`; returns its new alpha. In
/// glam's four lanes (one SSE operation each): p + w·(r, g, b, 1) is, lane by lane, the sums
/// p_k + w·rgb_k and p_a + w of a channel at a time, to the bit (what
/// `Window::composite_avx2` does eight pixels at a time).
#[inline(always)]
fn under_pixel(px: &mut [f32; 4], colour: Vec4, a: f32) -> f32 {
    let p = Vec4::from_array(*px);
    let w = (1.0 - p.w) * a;
    let q = p + Vec4::splat(w) * colour;
    *px = q.to_array();
    q.w
}

impl Window {
    /// `composite` of the `m` shaded pixels whose encoded colours are the planes `self.rgb`
    /// (`encode_planes`), eight pixels at a time in AVX2: each eight are loaded from their rows,
    /// transposed to planes, composited in one vector operation a component and transposed
    /// back (the same operations a pixel as `composite`, in the same order: the same bits,
    /// tested); the last, partial eight a pixel at a time. Where `composite` loaded, assembled
    /// and stored each pixel in a dozen instructions, with the encoded colours first
    /// transposed into pixels.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn composite_avx2(&mut self, m: usize, (accum, stride): (&mut [[f32; 4]], usize), y0: usize) -> u64 {
        use std::arch::x86_64::*;
        let m = m.min(WINDOW);
        let window = &mut accum[y0 * stride..];
        let a = self.texels[3].as_flattened();
        let [r, g, b] = &self.rgb;
        let (r, g, b) = (r.as_flattened(), g.as_flattened(), b.as_flattened());
        let whole = m / LANES;
        // Every pixel inside `window`: the largest row's index checked once for all of them
        // (a reduction that vectorises), not once each eight.
        let last = self.at[..whole * LANES].iter().copied().max().unwrap_or(0) as usize;
        assert!(whole == 0 || last * stride < window.len(), "a composited row outside the column");
        let ptr = window.as_mut_ptr().cast::<f32>();
        for k in 0..whole {
            let at: &[u32; LANES] = self.at[k * LANES..][..LANES].try_into().expect("8 rows");
            let px = |j: usize| at[j] as usize * stride * 4;
            // Safety: each pointer is to pixel `at[j]·stride` of `window`, and every such index
            // is at most `last·stride`, checked above to be inside it; the loads and stores are
            // of its four floats (unaligned ones). The rows are distinct (a window's pixels are
            // gathered once each), so no two lanes store to the same pixel.
            unsafe {
                // Lanes 0–3: pixels j, 4–7: pixels j + 4 (the halves' transposes give
                // planes in pixel order).
                let load = |j: usize| _mm256_set_m128(_mm_loadu_ps(ptr.add(px(j + 4))), _mm_loadu_ps(ptr.add(px(j))));
                let (v0, v1, v2, v3) = (load(0), load(1), load(2), load(3));
                let (t0, t1) = (_mm256_unpacklo_ps(v0, v1), _mm256_unpackhi_ps(v0, v1));
                let (t2, t3) = (_mm256_unpacklo_ps(v2, v3), _mm256_unpackhi_ps(v2, v3));
                let pr = _mm256_shuffle_ps::<0x44>(t0, t2);
                let pg = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let pb = _mm256_shuffle_ps::<0x44>(t1, t3);
                let pa = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let plane = |s: &[f32]| _mm256_loadu_ps(s[k * LANES..][..LANES].as_ptr());
                // `composite`'s w = (1 − p.w)·a and q = p + w·(r, g, b, 1) (w·1 is w).
                let w = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(1.0), pa), plane(a));
                let qr = _mm256_add_ps(pr, _mm256_mul_ps(w, plane(r)));
                let qg = _mm256_add_ps(pg, _mm256_mul_ps(w, plane(g)));
                let qb = _mm256_add_ps(pb, _mm256_mul_ps(w, plane(b)));
                let qa = _mm256_add_ps(pa, _mm256_mul_ps(w, _mm256_set1_ps(1.0)));
                _mm256_storeu_ps(self.alpha[k * LANES..][..LANES].as_mut_ptr(), qa);
                let (u0, u1) = (_mm256_unpacklo_ps(qr, qg), _mm256_unpackhi_ps(qr, qg));
                let (u2, u3) = (_mm256_unpacklo_ps(qb, qa), _mm256_unpackhi_ps(qb, qa));
                let out = [
                    _mm256_shuffle_ps::<0x44>(u0, u2),
                    _mm256_shuffle_ps::<0xEE>(u0, u2),
                    _mm256_shuffle_ps::<0x44>(u1, u3),
                    _mm256_shuffle_ps::<0xEE>(u1, u3),
                ];
                for (j, v) in out.into_iter().enumerate() {
                    _mm_storeu_ps(ptr.add(px(j)), _mm256_castps256_ps128(v));
                    _mm_storeu_ps(ptr.add(px(j + 4)), _mm256_extractf128_ps::<1>(v));
                }
            }
        }
        // The rest a pixel at a time, as `composite` does each.
        for j in whole * LANES..m {
            let colour = Vec4::new(r[j], g[j], b[j], 1.0);
            self.alpha[j] = under_pixel(&mut window[self.at[j] as usize * stride], colour, a[j]);
        }
        self.opaque_bits(m)
    }
}

/// For each mask of eight lanes, the lanes whose bit is set, in order, then zeros: the
/// permutation that packs the kept lanes to the front (`Window::gather_avx2`).
#[cfg(target_arch = "x86_64")]
static LEFT_PACK: [[i32; 8]; 256] = {
    let mut t = [[0; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut lane, mut n) = (0, 0);
        while lane < 8 {
            if mask >> lane & 1 == 1 {
                t[mask][n] = lane;
                n += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    t
};

/// A vector of eight i32 lanes from an array.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_i32(a: &[i32; 8]) -> std::arch::x86_64::__m256i {
    // Safety: reads the array's eight i32, all inside it.
    unsafe { std::arch::x86_64::_mm256_loadu_si256(a.as_ptr().cast()) }
}

/// `encode_fast` of the first `blocks` blocks of the colour planes, into `out` as the
/// pixels' four lanes (r, g, b, 1): a block's three encodings are three vector operations,
/// and its pixels are then stored by shuffles, a few for eight pixels, where assembling each
/// pixel from the planes took four instructions in the compositing loop.
#[inline(always)]
fn encode_blocks(rgb: &Lanes3, blocks: usize, out: &mut [[f32; 4]; WINDOW]) {
    for (b, out) in out.chunks_exact_mut(LANES).enumerate().take(blocks.min(BLOCKS)) {
        let mut e = [[0.0f32; LANES]; 3];
        for k in 0..3 {
            for j in 0..LANES {
                e[k][j] = encode_fast(rgb[k][b][j]);
            }
        }
        // Four pixels at a time: the planes' four lanes and a lane of ones, transposed (glam's
        // shuffles).
        for (h, out) in out.chunks_exact_mut(4).enumerate() {
            let lanes = |k: usize| Vec4::from_slice(&e[k][4 * h..4 * h + 4]);
            let pixels = glam::Mat4::from_cols(lanes(0), lanes(1), lanes(2), Vec4::ONE).transpose();
            for (c, o) in out.iter_mut().enumerate() {
                *o = pixels.col(c).to_array();
            }
        }
    }
}

/// `encode_fast` of the first `blocks` blocks of the colour planes, in place: the planes the
/// AVX2 compositing (`Window::composite_avx2`) reads.
#[inline(always)]
fn encode_planes(rgb: &mut Lanes3, blocks: usize) {
    for plane in rgb.iter_mut() {
        for block in plane.iter_mut().take(blocks.min(BLOCKS)) {
            for v in block.iter_mut() {
                *v = encode_fast(*v);
            }
        }
    }
}

/// The mask of the rows `[first, end)` within the window of rows `[y0, y0 + 64)`.
#[inline]
fn window_mask(y0: usize, first: usize, end: usize) -> u64 {
    let lo = first.saturating_sub(y0).min(WINDOW);
    let hi = (end - y0).min(WINDOW);
    // The lowest n bits (n = 0: none; a shift by 64 is None).
    let below = |n: usize| u64::MAX.checked_shr((WINDOW - n) as u32).unwrap_or(0);
    below(hi) & !below(lo)
}

/// The first `k` in `0..n` for which `pred` is false (`pred` true then false).
fn partition(n: usize, pred: impl Fn(usize) -> bool) -> usize {
    let (mut lo, mut hi) = (0, n);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if pred(mid) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Per-strip scratch for one shader's column type.
pub struct ColumnDrawer<C> {
    col: C,
    decode: &'static [f32; 256],
    /// Skip pixels that are already opaque (front-to-back early out).
    pub occlusion: bool,
    /// Walk only the view column's span (`RenderOptions::spans`).
    pub spans: bool,
    /// One column set-up and one vectorised run per window (`RenderOptions::hoist`).
    pub hoist: bool,
    /// Gather in AVX2 (`Window::gather_avx2`); set only where the CPU has it.
    avx2: bool,
    window: Box<Window>,
}

impl<C> ColumnDrawer<C> {
    /// Gathers in AVX2 when `on` and the CPU has it (`RenderOptions::avx2`).
    pub fn set_avx2(&mut self, on: bool) {
        self.avx2 = on && crate::simd::avx2_available();
    }
}

impl<C: Default> ColumnDrawer<C> {
    /// A drawer with fresh scratch, every skip on but `occlusion` as given.
    pub fn new(occlusion: bool) -> Self {
        ColumnDrawer {
            col: C::default(),
            decode: srgb8_to_linear_table(),
            occlusion,
            spans: true,
            hoist: true,
            avx2: false,
            window: Box::default(),
        }
    }

    /// Draws screen column `x` of `sprite` into `accum` (the column, top row first: row `y`
    /// is `accum[y * stride]`), whose opaque rows are the set bits of `opaque` (kept up to
    /// date here); returns the rows `[first, end)` it may have composited into, if any.
    #[inline(always)]
    pub fn draw<S: Shader<Column = C>>(
        &mut self,
        proj: &Projection,
        sprite: &DrawSprite,
        shader: &S,
        x: u32,
        (accum, stride): (&mut [[f32; 4]], usize),
        opaque: &mut [u64],
    ) -> Option<(usize, usize)> {
        let h = accum.len().div_ceil(stride);
        let map = ColumnMap::new(proj, &sprite.billboard, sprite.view, x, h, self.spans)?;
        let view = sprite.view;
        let (mut first, mut end) = (map.first, map.end);
        if self.occlusion {
            // Only the rows from the first to the last pixel not yet opaque; none: the column
            // is hidden and needs no shading set-up at all.
            let a = rowbits::first_clear(opaque, first, end)?;
            let b = rowbits::last_clear(opaque, first, end).unwrap_or(a);
            (first, end) = (a, b + 1);
        }
        let c = map.c;
        shader.column(c, &mut self.col);
        let column = &view.packed[c * view.height..(c + 1) * view.height];
        // Touch each cache line of the texel rows the column samples first: independent
        // loads that the core overlaps, so that a column's misses cost about one memory
        // latency rather than one per line (the gather loop below finds each line late).
        let (r_top, r_bottom) = (map.texel_row_at(first - map.first), map.texel_row_at(end - 1 - map.first));
        let touched = column[r_bottom..=r_top].iter().step_by(16).fold(0, |acc, t| acc | t);
        std::hint::black_box(touched);
        // A window of 64 rows at a time (one word of the opaque bits), each in four phases,
        // each a simple loop: the pixels to shade (not yet opaque, by the runs of clear bits,
        // which reads no pixel: in a row-major strip each pixel of a column is on a cache
        // line of its own; texel covered), their shading (vectorised by the shader), their
        // encoding, their compositing. A window's scratch stays in the first-level cache,
        // and its opaque bits are one word, stored once.
        let decode = self.decode;
        let win = &mut *self.window;
        let w0 = first / WINDOW;
        for (k, bits) in opaque[w0..=(end - 1) / WINDOW].iter_mut().enumerate() {
            let y0 = (w0 + k) * WINDOW;
            let mut open = window_mask(y0, first, end);
            if self.occlusion {
                open &= !*bits;
            }
            if open == 0 {
                continue;
            }
            // The texel rows of all the window's rows (vectorised; rows outside the range
            // are computed and not used), so that the gather is only loads, a test and
            // stores. Row y has k = y − map.first, as in `texel_row_at`.
            map.texel_rows(y0 as i32 - map.first as i32, &mut win.texrows);
            let m = if self.avx2 {
                // Safety: `avx2` is set only where the CPU has AVX2 (`set_avx2`).
                #[cfg(target_arch = "x86_64")]
                unsafe {
                    win.gather_avx2(open, column, decode)
                }
                #[cfg(not(target_arch = "x86_64"))]
                win.gather(open, column, decode)
            } else {
                win.gather(open, column, decode)
            };
            let rows = &win.rows[..m];
            if self.hoist {
                shader.pixels(&self.col, rows, &win.texels, &mut win.rgb);
            } else {
                // The column's set-up again for each pixel, and the pixel shaded alone (`pixel`
                // gives the bits `pixels` gives): what the hoisting saves.
                for (j, &r) in rows.iter().enumerate() {
                    shader.column(c, &mut self.col);
                    set_rgb(&mut win.rgb, j, shader.pixel(&self.col, r as usize, texel_of(&win.texels, j)));
                }
            }
            // Encoded in whole blocks (one vector operation a block and plane), and composited
            // on the encoded values.
            #[cfg(target_arch = "x86_64")]
            if self.avx2 {
                encode_planes(&mut win.rgb, m.div_ceil(LANES));
                // Safety: `avx2` is set only where the CPU has AVX2 (`set_avx2`).
                *bits |= unsafe { win.composite_avx2(m, (accum, stride), y0) };
                continue;
            }
            encode_blocks(&win.rgb, m.div_ceil(LANES), &mut win.encoded);
            *bits |= win.composite(m, (accum, stride), y0);
        }
        Some((first, end))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn window_mask_by_hand() {
        // Window of rows 64..128: the range 70..100 is bits 6..=35.
        assert_eq!(window_mask(64, 70, 100), ((1u64 << 30) - 1) << 6);
        // A range that starts above the window and ends below it covers all of it.
        assert_eq!(window_mask(64, 3, 500), u64::MAX);
        // Ends inside: rows 128..130 of the window from 128.
        assert_eq!(window_mask(128, 10, 130), 0b11);
        // Starts at the window's last row.
        assert_eq!(window_mask(0, 63, 64), 1 << 63);
    }

    /// The encoded pixels are each texel's three planes through `encode_fast`, and a 1, for
    /// the blocks asked for and no others.
    #[test]
    fn encode_blocks_transposes_the_encoded_planes() {
        let mut rgb: Lanes3 = [[[0.0; LANES]; BLOCKS]; 3];
        for (k, plane) in rgb.iter_mut().enumerate() {
            for (j, v) in plane.as_flattened_mut().iter_mut().enumerate() {
                *v = (k * 64 + j) as f32 / 150.0 - 0.1;
            }
        }
        let mut out = [[-7.0; 4]; WINDOW];
        encode_blocks(&rgb, 3, &mut out);
        for (j, got) in out.iter().enumerate() {
            let want = if j < 3 * LANES {
                let e = |k: usize| encode_fast(rgb[k][j / LANES][j % LANES]);
                [e(0), e(1), e(2), 1.0]
            } else {
                [-7.0; 4]
            };
            assert_eq!(got.map(f32::to_bits), want.map(f32::to_bits), "pixel {j}");
        }
    }

    proptest! {
        /// The window's gather takes exactly the open rows whose texel is covered, in order,
        /// with their texel rows and decoded texels: what a plain loop over the rows gives.
        #[test]
        fn window_gather_is_the_plain_loop(
            open in any::<u64>(),
            texrows in prop::collection::vec(0u32..40, 64),
            column in prop::collection::vec(prop_oneof![Just(0u32), any::<u32>()], 40),
        ) {
            let decode = srgb8_to_linear_table();
            let mut w = Window::default();
            w.texrows.copy_from_slice(&texrows);
            let m = w.gather(open, &column, decode);
            let want: Vec<(u32, u32, [f32; 4])> = (0..64)
                .filter(|&i| open >> i & 1 == 1 && column[texrows[i] as usize] >> 24 != 0)
                .map(|i| (i as u32, texrows[i], unpack_texel(decode, column[texrows[i] as usize])))
                .collect();
            prop_assert_eq!(m, want.len());
            for (k, (i, r, t)) in want.into_iter().enumerate() {
                prop_assert_eq!((w.at[k], w.rows[k]), (i, r));
                prop_assert_eq!(texel_of(&w.texels, k).map(f32::to_bits), t.map(f32::to_bits));
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    proptest! {
        /// The AVX2 gather keeps the rows, texel rows and texels the scalar one keeps, in the
        /// same order, to the bit.
        #[test]
        fn window_gather_avx2_is_gather(
            open in any::<u64>(),
            texrows in prop::collection::vec(0u32..40, 64),
            column in prop::collection::vec(prop_oneof![Just(0u32), Just(0x00ff_ffff), any::<u32>()], 40),
        ) {
            if !crate::simd::avx2_available() {
                return Ok(());
            }
            let decode = srgb8_to_linear_table();
            let (mut a, mut b) = (Window::default(), Window::default());
            a.texrows.copy_from_slice(&texrows);
            b.texrows.copy_from_slice(&texrows);
            let m = a.gather(open, &column, decode);
            // Safety: AVX2 is available (assumed above).
            let n = unsafe { b.gather_avx2(open, &column, decode) };
            prop_assert_eq!(m, n);
            prop_assert_eq!(&a.at[..m], &b.at[..m]);
            prop_assert_eq!(&a.rows[..m], &b.rows[..m]);
            for k in 0..m {
                prop_assert_eq!(texel_of(&a.texels, k).map(f32::to_bits), texel_of(&b.texels, k).map(f32::to_bits));
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    proptest! {
        /// The AVX2 compositing (from encoded planes) gives the pixels, alphas and opaque bits
        /// that the encoding into pixels and `composite` give, to the bit, for any rows of a
        /// window (all 64, none, runs with gaps), strides of a whole strip and a narrow last
        /// one, and pixels transparent, partly covered and opaque (NaN and negative values
        /// too: the same operations give the same bits).
        #[test]
        fn composite_avx2_is_composite(
            rows in prop_oneof![Just(0u64), Just(u64::MAX), Just(0x00ff_00ff_0f0f_7fffu64), any::<u64>()],
            stride in prop_oneof![Just(16usize), Just(5usize), Just(1usize)],
            y0 in prop_oneof![Just(0usize), Just(64usize)],
            pixels in prop::collection::vec(
                prop_oneof![Just([0.0f32; 4]), Just([0.2, 0.1, 0.05, 0.999]), any::<[f32; 4]>().prop_map(|p| p.map(|v| v % 2.0))],
                128 * 16,
            ),
            planes in prop::collection::vec(prop_oneof![Just(0.0f32), Just(1.0), -0.5f32..1.5, any::<f32>()], 4 * 64),
        ) {
            if !crate::simd::avx2_available() {
                return Ok(());
            }
            let (mut a, mut b) = (Window::default(), Window::default());
            let at: Vec<u32> = (0..64).filter(|&i| rows >> i & 1 == 1).collect();
            let m = at.len();
            for w in [&mut a, &mut b] {
                w.at[..m].copy_from_slice(&at);
                for k in 0..4 {
                    for j in 0..64 {
                        let v = planes[k * 64 + j];
                        // Alphas in [0, 1], as texels' are; colours anything.
                        let v = if k == 3 { v.abs().min(1.0) } else { v };
                        if k < 3 {
                            w.rgb[k][j / LANES][j % LANES] = v;
                        }
                        w.texels[k][j / LANES][j % LANES] = v;
                    }
                }
            }
            let h = y0 + 64;
            let (mut pa, mut pb) = (pixels[..h * stride].to_vec(), pixels[..h * stride].to_vec());
            encode_blocks(&a.rgb, m.div_ceil(LANES), &mut a.encoded);
            let bits_a = a.composite(m, (&mut pa, stride), y0);
            encode_planes(&mut b.rgb, m.div_ceil(LANES));
            // Safety: AVX2 is available (tested above).
            let bits_b = unsafe { b.composite_avx2(m, (&mut pb, stride), y0) };
            prop_assert_eq!(bits_a, bits_b);
            prop_assert_eq!(a.alpha[..m].iter().map(|v| v.to_bits()).collect::<Vec<_>>(), b.alpha[..m].iter().map(|v| v.to_bits()).collect::<Vec<_>>());
            let bits = |p: &[[f32; 4]]| p.iter().map(|q| q.map(f32::to_bits)).collect::<Vec<_>>();
            prop_assert_eq!(bits(&pa), bits(&pb));
        }
    }

    /// The vectorised texel rows are `texel_row_at`'s, row for row, for maps that magnify,
    /// minify, start below the span or run past it.
    #[test]
    fn texel_rows_are_texel_row_at() {
        let maps = [(511.7, 0.37, 0, 511), (300.2, 2.9, 40, 260), (12.0, 0.01, 3, 9), (1e4, 1.3, 0, 7000)];
        for (r0, dr, lo, hi) in maps {
            let map = ColumnMap { c: 0, first: 10, end: 700, r0, dr, lo, hi };
            for k0 in [0, 1, 7, 333] {
                let mut out = vec![0; 690 - k0];
                map.texel_rows(k0 as i32, &mut out);
                for (i, &r) in out.iter().enumerate() {
                    assert_eq!(r as usize, map.texel_row_at(k0 + i), "r0 {r0} dr {dr} k {}", k0 + i);
                }
            }
        }
    }
}
