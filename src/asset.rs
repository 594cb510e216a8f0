//! Sprite assets (SPEC §2): `sprite.toml` and its reference views, decoded for the frame path.
//!
//! Input: an asset folder. Output: a `SpriteAsset` whose views are stored column-major with
//! row 0 at the bottom (the frame walks columns bottom-up), in linear light with straight
//! alpha, each with its per-column opaque spans (the paper's Y1, Y2 and C_resY, §3.3) and a
//! mip chain so that a sprite is shaded near the size it covers on screen.

use crate::error::{Error, Result};
use crate::scene::{parse_toml, read_text};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Largest side of a view image.
pub const MAX_VIEW_SIDE: u32 = 8192;
/// Most reference views of one sprite.
pub const MAX_VIEWS: u32 = 1024;
/// Most texels of all views of one sprite together (level 0), about 1 GiB of decoded albedo.
pub const MAX_TEXELS: u64 = 1 << 26;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpriteFile {
    radius: f64,
    height: f64,
    views: i64,
    albedo: String,
    normal: Option<String>,
    depth: Option<String>,
    #[serde(default, deserialize_with = "crate::scene::exact_opt")]
    depth_range: Option<[f64; 2]>,
    /// S_res of the paper (§3.1): the shading map has 2·S_res rim components. Default: the
    /// views' width.
    map_resolution: Option<i64>,
}

/// The longest run of texels of packed column `col` whose alpha is 255 (the lowest on ties).
fn longest_solid_run(col: &[u32]) -> Option<Span> {
    let (mut best, mut start): (Option<Span>, Option<usize>) = (None, None);
    for r in 0..=col.len() {
        let solid = r < col.len() && col[r] >> 24 == 255;
        match (solid, start) {
            (true, None) => start = Some(r),
            (false, Some(a)) => {
                if best.is_none_or(|b| r - a > (b.y2 - b.y1 + 1) as usize) {
                    best = Some(Span { y1: a as u32, y2: (r - 1) as u32 });
                }
                start = None;
            }
            _ => {}
        }
    }
    best
}

/// The opaque run of one image column: rows `y1..=y2` from the bottom (SPEC §4, "Spans").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    pub y1: u32,
    pub y2: u32,
}

impl Span {
    /// C_resY = Y2 − Y1.
    pub fn res_y(&self) -> u32 {
        self.y2 - self.y1
    }
}

/// One reference view (or a mip level of one, or a morphed in-between view).
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    pub width: usize,
    pub height: usize,
    /// Linear RGB + straight coverage alpha, column-major, bottom row first: `c * height + r`.
    /// Empty in a morph made for a mode that shades only the packed albedo
    /// (`morph::packed_only`).
    pub albedo: Vec<[f32; 4]>,
    /// Normals in the object frame, same layout; zero where uncovered. The mean normal over
    /// the texel: unit where the surface is flat within it, shorter where it turns (the
    /// bake's layers and the mip levels' coverage-weighted means keep that length, so that
    /// Lambert shading with it is the texel's mean shading).
    pub normal: Option<Vec<[f32; 3]>>,
    /// Signed distance along −d(φ) from the axis plane, metres (object units), same layout.
    pub depth: Option<Vec<f32>>,
    /// Per column, the opaque span, or `None` for an empty column.
    pub spans: Vec<Option<Span>>,
    /// Per column, the longest run of solid texels (packed alpha 255, which the compositor
    /// draws with alpha exactly 1), or `None`: what the frame's occlusion record counts as
    /// opaque before drawing the view.
    pub solid: Vec<Option<Span>>,
    /// The albedo packed to four bytes a texel (`color::pack_texel`), same layout: what the
    /// compositor fetches (a quarter of the memory traffic of the f32 layer; exact for views
    /// decoded from 8-bit images, within half an 8-bit step for mip levels and morphs).
    pub packed: Vec<u32>,
    /// Per texel (same layout), whether it is covered (albedo alpha above 0): kept instead
    /// of the f32 albedo by a morph made for a mode that reads the albedo only packed
    /// (`MorphParams::albedo` false), one byte a texel for sixteen; empty otherwise.
    pub coverage: Vec<bool>,
}

impl View {
    /// Index of column `c`, row `r` (from the bottom).
    #[inline]
    pub fn idx(&self, c: usize, r: usize) -> usize {
        c * self.height + r
    }

    /// Whether texel `i` is covered: its albedo's alpha above 0, or its coverage flag in a
    /// view kept without the f32 albedo (the same answer: the flag is that test, made when
    /// the morph wrote the texel).
    #[inline]
    pub fn is_covered(&self, i: usize) -> bool {
        match self.albedo.get(i) {
            Some(a) => a[3] > 0.0,
            None => self.coverage[i],
        }
    }

    /// The bytes its layers hold on the heap (what a kept morph costs the cache).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(&self.albedo[..])
            + self.normal.as_deref().map_or(0, size_of_val)
            + self.depth.as_deref().map_or(0, size_of_val)
            + size_of_val(&self.spans[..])
            + size_of_val(&self.solid[..])
            + size_of_val(&self.packed[..])
            + size_of_val(&self.coverage[..])
    }

    /// Recomputes the per-column spans and solid runs from the alpha channel, and the packed
    /// albedo: to be called whenever the albedo changes.
    pub fn compute_spans(&mut self) {
        let mut spans: Vec<Option<Span>> = self
            .albedo
            .chunks_exact(self.height.max(1))
            .map(|col| {
                let y1 = col.iter().position(|p| p[3] > 0.0)?;
                let y2 = col.iter().rposition(|p| p[3] > 0.0)?;
                Some(Span { y1: y1 as u32, y2: y2 as u32 })
            })
            .collect();
        spans.resize(self.width, None);
        self.packed = crate::color::pack_texels(&self.albedo);
        self.set_spans_from_packed(spans);
    }

    /// Sets the spans (found from the albedo's alpha as `compute_spans` finds them) and the
    /// solid runs from the packed layer, already set: for a view made with its packed albedo
    /// (a morph), whose f32 albedo need not be kept or read again.
    pub fn set_spans_from_packed(&mut self, spans: Vec<Option<Span>>) {
        debug_assert_eq!(spans.len(), self.width);
        self.spans = spans;
        // A solid texel is covered, so a column's solid runs lie within its span.
        let columns = self.spans.iter().zip(self.packed.chunks_exact(self.height.max(1)));
        self.solid = columns
            .map(|(sp, col)| {
                let sp = (*sp)?;
                let run = longest_solid_run(&col[sp.y1 as usize..=sp.y2 as usize])?;
                Some(Span { y1: run.y1 + sp.y1, y2: run.y2 + sp.y1 })
            })
            .collect();
        self.solid.resize(self.width, None);
    }

    /// A view from row-major, top-first data (as images are stored).
    pub fn from_rows(
        width: usize,
        height: usize,
        albedo: &[[f32; 4]],
        normal: Option<&[[f32; 3]]>,
        depth: Option<&[f32]>,
    ) -> View {
        let flip = |c: usize, r: usize| (height - 1 - r) * width + c;
        let mut v = View {
            width,
            height,
            albedo: (0..width * height).map(|i| albedo[flip(i / height, i % height)]).collect(),
            normal: normal.map(|n| (0..width * height).map(|i| n[flip(i / height, i % height)]).collect()),
            depth: depth.map(|d| (0..width * height).map(|i| d[flip(i / height, i % height)]).collect()),
            spans: Vec::new(),
            solid: Vec::new(),
            packed: Vec::new(),
            coverage: Vec::new(),
        };
        v.compute_spans();
        v
    }

    /// A view of albedo alone, already in the view's layout (column-major, bottom row
    /// first), with its spans, solid runs and packed albedo.
    pub fn from_columns(width: usize, height: usize, albedo: Vec<[f32; 4]>) -> View {
        let mut v = View {
            width,
            height,
            albedo,
            normal: None,
            depth: None,
            spans: Vec::new(),
            solid: Vec::new(),
            packed: Vec::new(),
            coverage: Vec::new(),
        };
        v.compute_spans();
        v
    }

    /// The next mip level: half the size (rounded up), 2×2 box filter weighted by coverage.
    pub fn downsample(&self) -> View {
        let (w, h) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let mut out = View {
            width: w,
            height: h,
            albedo: vec![[0.0; 4]; w * h],
            normal: self.normal.as_ref().map(|_| vec![[0.0; 3]; w * h]),
            depth: self.depth.as_ref().map(|_| vec![0.0; w * h]),
            spans: Vec::new(),
            solid: Vec::new(),
            packed: Vec::new(),
            coverage: Vec::new(),
        };
        for c in 0..w {
            for r in 0..h {
                self.filter_into(&mut out, c, r);
            }
        }
        out.compute_spans();
        out
    }

    fn filter_into(&self, out: &mut View, c: usize, r: usize) {
        let mut acc = [0.0f32; 4];
        let (mut n, mut d, mut wsum) = ([0.0f32; 3], 0.0f32, 0.0f32);
        let mut count = 0.0f32;
        for (dc, dr) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let (sc, sr) = (2 * c + dc, 2 * r + dr);
            if sc >= self.width || sr >= self.height {
                continue;
            }
            count += 1.0;
            let i = self.idx(sc, sr);
            let p = self.albedo[i];
            for k in 0..3 {
                acc[k] += p[k] * p[3];
            }
            acc[3] += p[3];
            wsum += p[3];
            if let Some(nl) = &self.normal {
                for k in 0..3 {
                    n[k] += nl[i][k] * p[3];
                }
            }
            if let Some(dl) = &self.depth {
                d += dl[i] * p[3];
            }
        }
        let o = out.idx(c, r);
        let a = acc[3] / count;
        out.albedo[o] = if wsum > 0.0 { [acc[0] / wsum, acc[1] / wsum, acc[2] / wsum, a] } else { [0.0; 4] };
        if let Some(nl) = &mut out.normal {
            // The coverage-weighted mean normal, not renormalised (see `View::normal`).
            nl[o] = if wsum > 0.0 { [n[0] / wsum, n[1] / wsum, n[2] / wsum] } else { [0.0; 3] };
        }
        if let Some(dl) = &mut out.depth {
            dl[o] = if wsum > 0.0 { d / wsum } else { 0.0 };
        }
    }
}

/// A mip chain: level 0 is the full view, each next level half the size, down to one row.
pub fn mip_chain(base: View) -> Vec<View> {
    let mut levels = vec![base];
    while let Some(last) = levels.last() {
        if last.width <= 1 && last.height <= 1 {
            break;
        }
        let next = last.downsample();
        levels.push(next);
    }
    levels
}

/// A sprite asset: the object's support size and its reference views.
#[derive(Debug)]
pub struct SpriteAsset {
    pub dir: PathBuf,
    /// R: support radius = half the image width, metres.
    pub radius: f32,
    /// H: height the image covers, metres.
    pub height: f32,
    /// Per reference view k (taken from yaw 2πk/K), its mip chain.
    pub views: Vec<Vec<View>>,
    /// S_res: the shading map has 2·S_res rim components at level 0.
    pub map_resolution: usize,
    pub has_normal: bool,
    pub has_depth: bool,
    pub notes: Vec<String>,
    /// Assets derived from this one's coverage for the image-only modes, built on first use
    /// (`for_mode`, `crate::derive`).
    pub derived: crate::derive::DerivedCache,
}

impl SpriteAsset {
    /// The asset whose layers `mode` shades: this one for the paper's modes and `normalmap`;
    /// for the image-only modes (`silhouette`, `hull`, `hull-shadow`) the asset derived from
    /// this one's coverage alone, built on first use and cached.
    pub fn for_mode(&self, mode: crate::shade::Mode) -> &SpriteAsset {
        crate::derive::for_mode(self, mode)
    }

    /// Number of reference views K.
    pub fn view_count(&self) -> usize {
        self.views.len()
    }

    /// Width and height of level 0.
    pub fn size(&self) -> (usize, usize) {
        (self.views[0][0].width, self.views[0][0].height)
    }

    /// Loads `dir/sprite.toml` and every view it names.
    pub fn load(dir: &Path) -> Result<SpriteAsset> {
        let toml_path = dir.join("sprite.toml");
        let text = read_text(&toml_path)?;
        let mut f: SpriteFile = parse_toml(&toml_path, &text)?;
        // At the key's line where it is written plainly (top-level keys: from line 1).
        let bad = |key: &str, m: String| Error::Invalid {
            path: toml_path.clone(),
            line: crate::scene::key_line(&text, 1, key),
            message: m,
        };
        if !(f.radius.is_finite() && f.radius as f32 > 0.0 && f.radius < 1e6) {
            return Err(bad(
                "radius",
                format!("`radius` must be a finite number in (0, 1e6), got {}", crate::error::show_number(f.radius)),
            ));
        }
        if !(f.height.is_finite() && f.height as f32 > 0.0 && f.height < 1e6) {
            return Err(bad(
                "height",
                format!("`height` must be a finite number in (0, 1e6), got {}", crate::error::show_number(f.height)),
            ));
        }
        if f.views < 1 || f.views > MAX_VIEWS as i64 {
            return Err(bad("views", format!("`views` must be in 1..={MAX_VIEWS}, got {}", f.views)));
        }
        let k = f.views as usize;
        // The file patterns checked here, at their lines (as a view is loaded, an error
        // could name only the file).
        for (key, pattern) in [("albedo", Some(&f.albedo)), ("normal", f.normal.as_ref()), ("depth", f.depth.as_ref())]
        {
            if let Some(Err(m)) = pattern.map(|p| expand(p, 0)) {
                return Err(bad(key, m));
            }
        }
        // An optional layer named but missing for some view is left out, with a note, as if
        // it were not named (SPEC §2: a missing optional layer switches off what needs it,
        // never an error); a file that is there but bad is still an error.
        let mut missing = Vec::new();
        for (key, layer) in [("normal", &mut f.normal), ("depth", &mut f.depth)] {
            let absent = layer
                .as_ref()
                .and_then(|p| (0..k).filter_map(|v| expand(p, v).ok()).map(|n| dir.join(n)).find(|p| !p.exists()));
            if let Some(path) = absent {
                missing.push(format!(
                    "{}: the {key} layer's {} is missing, so the layer is left out",
                    dir.display(),
                    path.display()
                ));
                *layer = None;
            }
        }
        let depth_range = match (&f.depth, f.depth_range) {
            // The support's own depth, −R..R from the axis plane (what `bake` writes).
            (Some(_), None) => [-f.radius, f.radius],
            // Bounded as the radius is: beyond, lo and hi (or hi − lo) overflow f32 and every
            // depth decodes to ±∞ or NaN (a morph of such views came out empty).
            (_, Some([a, b])) if !(a.abs() <= 1e6 && b.abs() <= 1e6 && (a as f32) < (b as f32)) => {
                return Err(bad(
                    "depth_range",
                    format!(
                        "`depth_range` must be two numbers [lo, hi] within -1e6..=1e6 with lo < hi, got [{}, {}]",
                        crate::error::show_number(a),
                        crate::error::show_number(b)
                    ),
                ))
            }
            (_, r) => r.unwrap_or([0.0, 1.0]),
        };
        let mut loaded = Vec::with_capacity(k);
        let mut texels = 0u64;
        for view in 0..k {
            let expect = loaded.first().map(|v: &View| (v.width, v.height));
            loaded.push(load_view(dir, &f, view, depth_range, expect, &mut texels)?);
        }
        let (w, _) = (loaded[0].width, loaded[0].height);
        let map_resolution = match f.map_resolution {
            None => w,
            Some(m) if (1..=65536).contains(&m) => m as usize,
            Some(m) => return Err(bad("map_resolution", format!("`map_resolution` must be in 1..=65536, got {m}"))),
        };
        let mut notes = missing;
        let name = dir.display();
        if f.normal.is_none() {
            notes.push(format!("{name}: no normal layer: mode `normalmap` falls back to `cylinder` for this sprite"));
        }
        if f.depth.is_none() {
            notes.push(format!(
                "{name}: no depth layer: morphing cross-dissolves, `normalmap` falls back to `cylinder`"
            ));
        }
        Ok(SpriteAsset {
            dir: dir.to_path_buf(),
            radius: f.radius as f32,
            height: f.height as f32,
            views: loaded.into_iter().map(mip_chain).collect(),
            map_resolution,
            has_normal: f.normal.is_some(),
            has_depth: f.depth.is_some(),
            notes,
            derived: Default::default(),
        })
    }
}

/// Expands every `{k}` / `{k:0N}` in a file-name pattern (at least one).
pub fn expand(pattern: &str, k: usize) -> std::result::Result<String, String> {
    if !pattern.contains("{k") {
        return Err(format!("file pattern `{pattern}` has no `{{k}}` or `{{k:02}}` placeholder for the view index"));
    }
    let (mut out, mut rest) = (String::new(), pattern);
    while let Some(open) = rest.find("{k") {
        let close = rest[open..]
            .find('}')
            .map(|c| c + open)
            .ok_or_else(|| format!("file pattern `{pattern}`: unclosed `{{`"))?;
        let num = match &rest[open + 2..close] {
            "" => k.to_string(),
            s if s.starts_with(":0") => {
                let w: usize = s[2..].parse().map_err(|_| format!("file pattern `{pattern}`: bad width `{s}`"))?;
                if w > 16 {
                    return Err(format!("file pattern `{pattern}`: width {w} is too large"));
                }
                format!("{k:0w$}")
            }
            s => return Err(format!("file pattern `{pattern}`: unknown format `{s}`; expected `{{k}}` or `{{k:02}}`")),
        };
        out.push_str(&rest[..open]);
        out.push_str(&num);
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn load_view(
    dir: &Path,
    f: &SpriteFile,
    k: usize,
    range: [f64; 2],
    expect: Option<(usize, usize)>,
    texels: &mut u64,
) -> Result<View> {
    let toml_path = dir.join("sprite.toml");
    let name = |p: &str| expand(p, k).map(|n| dir.join(n)).map_err(|m| Error::invalid(&toml_path, m));
    let albedo_path = name(&f.albedo)?;
    // Bound the whole sprite by view 0's header before any view's pixels are decoded.
    if let Some((w, h)) = expect.is_none().then(|| png_dimensions(&albedo_path)).flatten() {
        if w as u64 * h as u64 * f.views as u64 > MAX_TEXELS {
            return Err(Error::image(
                &albedo_path,
                format!(
                    "is {w}x{h}: {} views of that size are more than the {MAX_TEXELS} texels a sprite may have",
                    f.views
                ),
            ));
        }
    }
    let img = decode_png(&albedo_path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if let Some((ew, eh)) = expect.filter(|&e| e != (w, h)) {
        return Err(Error::image(
            &albedo_path,
            format!("is {w}x{h}, but view 0 is {ew}x{eh}: all views must have the same size"),
        ));
    }
    *texels += (w * h) as u64;
    if *texels > MAX_TEXELS {
        return Err(Error::image(
            &albedo_path,
            format!("the views of this sprite add up to more than {MAX_TEXELS} texels"),
        ));
    }
    let albedo = crate::color::LinearImage::from_rgba8(&img.to_rgba8()).data;
    let normal = match &f.normal {
        Some(p) => Some(load_normals(&name(p)?, w, h)?),
        None => None,
    };
    let depth = match &f.depth {
        Some(p) => Some(load_depth(&name(p)?, w, h, range)?),
        None => None,
    };
    Ok(View::from_rows(w, h, &albedo, normal.as_deref(), depth.as_deref()))
}

/// The size a PNG's header claims, without decoding it (`None` if it has no readable header).
fn png_dimensions(path: &Path) -> Option<(u32, u32)> {
    image::ImageReader::open(path).ok()?.with_guessed_format().ok()?.into_dimensions().ok()
}

/// Decodes a PNG with bounds checked before any pixel memory is allocated.
pub fn decode_png(path: &Path) -> Result<image::DynamicImage> {
    let mut reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    if reader.format() != Some(image::ImageFormat::Png) {
        return Err(Error::image(path, "is not a PNG file (expected the PNG signature)"));
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_VIEW_SIDE);
    limits.max_image_height = Some(MAX_VIEW_SIDE);
    limits.max_alloc = Some(1 << 30);
    reader.limits(limits);
    reader.decode().map_err(|e| {
        // The bound is named only where it is the cause (not for a truncated file or a bad CRC).
        let hint = match e {
            image::ImageError::Limits(_) => format!(" (images may be at most {MAX_VIEW_SIDE}x{MAX_VIEW_SIDE})"),
            _ => String::new(),
        };
        Error::image(path, format!("cannot be decoded as PNG{hint}: {e}"))
    })
}

fn check_size(path: &Path, img: &image::DynamicImage, w: usize, h: usize) -> Result<()> {
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(Error::image(path, format!("is {}x{}, but its albedo view is {w}x{h}", img.width(), img.height())));
    }
    Ok(())
}

fn load_normals(path: &Path, w: usize, h: usize) -> Result<Vec<[f32; 3]>> {
    let img = decode_png(path)?;
    check_size(path, &img, w, h)?;
    Ok(img
        .to_rgba8()
        .pixels()
        .map(|p| {
            let v = glam::Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) / 127.5 - 1.0;
            if p[3] == 0 {
                [0.0; 3]
            } else {
                // The layer's length is kept (mean normals, see `View::normal`); 8-bit codes
                // of a unit normal may decode a little longer than 1.
                v.clamp_length_max(1.0).to_array()
            }
        })
        .collect())
}

fn load_depth(path: &Path, w: usize, h: usize, [lo, hi]: [f64; 2]) -> Result<Vec<f32>> {
    let img = decode_png(path)?;
    check_size(path, &img, w, h)?;
    Ok(img.to_luma16().pixels().map(|p| (lo + (hi - lo) * p[0] as f64 / 65535.0) as f32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expand_patterns() {
        assert_eq!(expand("albedo_{k:02}.png", 3).unwrap(), "albedo_03.png");
        assert_eq!(expand("v{k}.png", 12).unwrap(), "v12.png");
        assert!(expand("albedo.png", 1).is_err());
        assert!(expand("a{k:x}.png", 1).is_err());
        assert_eq!(expand("v{k:02}_{k}.png", 7).unwrap(), "v07_7.png", "every placeholder");
        assert!(expand("v{k}_{k:x}.png", 7).is_err(), "a bad second placeholder");
    }

    fn column_view(alpha: &[f32]) -> View {
        let rows: Vec<[f32; 4]> = alpha.iter().map(|&a| [0.5, 0.5, 0.5, a]).collect();
        View::from_rows(1, alpha.len(), &rows, None, None)
    }

    #[test]
    fn spans_count_from_the_bottom() {
        // Rows top to bottom: transparent, opaque, opaque, transparent, transparent.
        let v = column_view(&[0.0, 1.0, 1.0, 0.0, 0.0]);
        assert_eq!(v.spans, vec![Some(Span { y1: 2, y2: 3 })]);
        assert_eq!(v.spans[0].unwrap().res_y(), 1);
        assert_eq!(column_view(&[0.0, 0.0]).spans, vec![None]);
    }

    #[test]
    fn mip_chain_ends_at_one_texel_and_keeps_coverage() {
        let rows: Vec<[f32; 4]> = (0..6 * 5).map(|i| [1.0, 0.0, 0.0, if i % 2 == 0 { 1.0 } else { 0.0 }]).collect();
        let chain = mip_chain(View::from_rows(6, 5, &rows, None, None));
        let last = chain.last().unwrap();
        assert_eq!((last.width, last.height), (1, 1));
        assert_eq!(chain[1].width, 3);
        assert_eq!(chain[1].height, 3);
        // Colour of covered texels is kept (not darkened by transparent neighbours).
        assert!(chain.iter().all(|v| v.albedo.iter().all(|p| p[3] == 0.0 || p[0] == 1.0)));
    }
}
