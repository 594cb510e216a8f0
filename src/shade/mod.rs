//! Shading stage: relights a sprite's (morphed) view for the scene's lights.
//!
//! Input: a view (albedo, optional normal and depth layers), the sprite's facing, the lights
//! relative to the sprite. Output: linear colour per texel, through the `Shader` trait whose
//! `column` hoists all per-column work out of the per-pixel `pixel`. The mode is chosen when a
//! sprite's work is set up, never per pixel. The paper's model (eq. 1–7) is in `support` and
//! `cylinder`; `basic` holds the comparison modes.

pub mod basic;
pub mod cylinder;
pub mod support;

pub use basic::{FlatShader, NormalMapShader, UnshadedShader};
pub use cylinder::{CylinderShader, Facing};
pub use support::{ShadeLight, SupportMaps};

/// The shape the shaders' vectorised runs (`Shader::pixels`) work in: chunks of `CHUNK`
/// texels, each `BLOCKS` blocks of `LANES` (one AVX2 vector of f32), the last block padded.
/// Whole blocks keep the loops free of scalar tails, which a column's short runs paid again
/// and again.
pub(crate) const LANES: usize = 8;
pub(crate) const CHUNK: usize = 64;
pub(crate) const BLOCKS: usize = CHUNK / LANES;

/// One value per texel of a chunk for each of `K` components: component k of texel j at
/// `[k][j / LANES][j % LANES]` (planes, so that a block of a component is one vector).
pub(crate) type Lanes<const K: usize> = [[[f32; LANES]; BLOCKS]; K];

/// Three components (a colour, a normal, a point) of a chunk's texels.
pub(crate) type Lanes3 = Lanes<3>;

/// Eq. 7's last step over the first `blocks` blocks of a chunk: colour = albedo·(ambient +
/// lit), `lit` the chunk's summed light terms, plane by plane (one vector operation a block;
/// the padded lanes get values that are never used).
#[inline(always)]
pub(crate) fn finish_chunk(albedo: &Lanes<4>, ambient: f32, lit: &Lanes3, blocks: usize, out: &mut Lanes3) {
    for k in 0..3 {
        for b in 0..blocks {
            for j in 0..LANES {
                out[k][b][j] = albedo[k][b][j] * (ambient + lit[k][b][j]);
            }
        }
    }
}

/// Texel `j` of a chunk's planes, as RGBA.
#[inline(always)]
pub(crate) fn texel_of(albedo: &Lanes<4>, j: usize) -> [f32; 4] {
    let (b, l) = (j / LANES % BLOCKS, j % LANES);
    [albedo[0][b][l], albedo[1][b][l], albedo[2][b][l], albedo[3][b][l]]
}

/// Writes `rgb` as texel `j` of a chunk's colour planes.
#[inline(always)]
pub(crate) fn set_rgb(out: &mut Lanes3, j: usize, rgb: [f32; 3]) {
    let (b, l) = (j / LANES % BLOCKS, j % LANES);
    (out[0][b][l], out[1][b][l], out[2][b][l]) = (rgb[0], rgb[1], rgb[2]);
}

/// `Shader::pixels` over any number of texels given as RGBA, a chunk at a time: the run's
/// values texel by texel, for the tests that hold them against `pixel`.
#[cfg(test)]
pub(crate) fn pixels_of<S: Shader>(s: &S, col: &S::Column, rows: &[u32], texels: &[[f32; 4]]) -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(rows.len());
    for (rows, texels) in rows.chunks(CHUNK).zip(texels.chunks(CHUNK)) {
        let mut albedo: Lanes<4> = [[[f32::NAN; LANES]; BLOCKS]; 4];
        for (j, t) in texels.iter().enumerate() {
            for (k, &v) in t.iter().enumerate() {
                albedo[k][j / LANES][j % LANES] = v;
            }
        }
        let mut rgb: Lanes3 = [[[f32::NAN; LANES]; BLOCKS]; 3];
        s.pixels(col, rows, &albedo, &mut rgb);
        out.extend((0..rows.len()).map(|j| std::array::from_fn(|k| rgb[k][j / LANES][j % LANES])));
    }
    out
}

/// Shades the texels of one view, a column at a time.
pub trait Shader: Sync {
    /// Per-column state, reused between columns to avoid allocation.
    type Column: Default + Send;
    /// Prepares image column `c`: everything that does not depend on the row.
    fn column(&self, c: usize, col: &mut Self::Column);
    /// Linear RGB of the texel in row `r` (from the bottom) of the prepared column.
    fn pixel(&self, col: &Self::Column, r: usize, albedo: [f32; 4]) -> [f32; 3];
    /// `pixel` for up to `CHUNK` texels of the prepared column (rows `rows`, the albedo of
    /// texel j in `albedo`'s planes at j), written to `out`'s planes at j: the same values, in
    /// a form the compiler can vectorise. Lanes past `rows.len()` are padding, in and out.
    fn pixels(&self, col: &Self::Column, rows: &[u32], albedo: &Lanes<4>, out: &mut Lanes3) {
        for (j, &r) in rows.iter().enumerate() {
            set_rgb(out, j, self.pixel(col, r as usize, texel_of(albedo, j)));
        }
    }
}

/// Which layers of a sprite asset a mode needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layers {
    Albedo,
    AlbedoNormalDepth,
}

/// A shading mode (SPEC §4, "Modes").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum Mode {
    /// The albedo as it is.
    Unshaded,
    /// The conventional model the paper criticises: one normal for the whole sprite.
    Flat,
    /// The paper's cylindrical shading support, with the cull that never changes a pixel.
    #[default]
    Cylinder,
    /// The paper's model with its sub-space test as printed.
    CylinderLiteral,
    /// Per-pixel normals and positions from the normal and depth layers: the upper bound.
    NormalMap,
    /// Beyond the paper, from the RGBA views alone: each row's opaque run as a circle.
    Silhouette,
    /// Beyond the paper, from the RGBA views alone: the visual hull of all K silhouettes.
    Hull,
    /// `hull` with self-shadowing against the hull.
    HullShadow,
}

impl Mode {
    /// Every mode, in the order `spritewalk modes` lists them.
    pub const ALL: [Mode; 8] = [
        Mode::Unshaded,
        Mode::Flat,
        Mode::Cylinder,
        Mode::CylinderLiteral,
        Mode::NormalMap,
        Mode::Silhouette,
        Mode::Hull,
        Mode::HullShadow,
    ];

    /// The name used in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Unshaded => "unshaded",
            Mode::Flat => "flat",
            Mode::Cylinder => "cylinder",
            Mode::CylinderLiteral => "cylinder-literal",
            Mode::NormalMap => "normalmap",
            Mode::Silhouette => "silhouette",
            Mode::Hull => "hull",
            Mode::HullShadow => "hull-shadow",
        }
    }

    /// The mode of a name, if any.
    pub fn from_name(name: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.name() == name)
    }

    /// All names, for error messages.
    pub fn names() -> Vec<&'static str> {
        Mode::ALL.iter().map(|m| m.name()).collect()
    }

    /// The layers the mode needs.
    pub fn layers(self) -> Layers {
        match self {
            Mode::NormalMap => Layers::AlbedoNormalDepth,
            _ => Layers::Albedo,
        }
    }

    /// Whether the mode shades with a view's normal and depth layers (its asset's, or the
    /// ones derived for it): a morph made for any other mode needs only the albedo.
    pub fn shades_normals(self) -> bool {
        matches!(self, Mode::NormalMap | Mode::Silhouette | Mode::Hull | Mode::HullShadow)
    }

    /// Whether the mode shades the whole view up front from its f32 albedo (`hull-shadow`,
    /// `derive::prepare_view`); the others read the albedo only packed, as the compositor
    /// gathers it, so that a morph made for them need not keep the f32 layer.
    pub fn preshades(self) -> bool {
        self == Mode::HullShadow
    }

    /// One line on what the mode does.
    pub fn description(self) -> &'static str {
        match self {
            Mode::Unshaded => "the albedo as it is, no lighting",
            Mode::Flat => "conventional billboard lighting: one normal (towards the viewer) and light vectors at the support's centre for the whole sprite",
            Mode::Cylinder => "the paper's cylindrical shading support (eq. 1-7 as SPEC 4 reads them), lights culled only where they provably add nothing",
            Mode::CylinderLiteral => "the paper's model with its sub-space test as printed (drops overhead lights, jumps when a light crosses the axis)",
            Mode::NormalMap => "per-pixel normals from the normal layer and light vectors at each pixel's 3D point from the depth layer (a texel whose mean normal is short, its normals spread, shades the mean of the clamp over that spread): the upper bound; falls back to cylinder without those layers",
            Mode::Silhouette => "normals and depth from each view's silhouette alone: each row's opaque run taken as a circle, tilted by how its width and centre change with height; then shaded per pixel like normalmap",
            Mode::Hull => "normals and depth from the visual hull that all K silhouettes carve together (exact per row, normals blended across the hull's facets), derived once per asset; then shaded per pixel like normalmap",
            Mode::HullShadow => "hull, plus self-shadowing: each light is tested against a voxel grid of the visual hull (slower: shades the whole view up front)",
        }
    }

    /// Whether the mode uses the paper's support maps, and with the literal sub-space test.
    pub fn support_maps(self) -> Option<bool> {
        match self {
            Mode::Cylinder => Some(false),
            Mode::CylinderLiteral => Some(true),
            _ => None,
        }
    }

    /// The mode actually used for an asset: a mode whose layers the asset lacks falls back.
    pub fn for_asset(self, asset: &crate::asset::SpriteAsset) -> Mode {
        match self.layers() {
            Layers::AlbedoNormalDepth if !(asset.has_normal && asset.has_depth) => Mode::Cylinder,
            _ => self,
        }
    }

    /// Whether every asset has the layers this mode needs.
    pub fn layers_available(self, assets: &[std::sync::Arc<crate::asset::SpriteAsset>]) -> bool {
        assets.iter().all(|a| self.for_asset(a) == self)
    }
}

/// The shader of one sprite, chosen once when its work is set up.
pub enum SpriteShader<'a> {
    Unshaded(UnshadedShader),
    Flat(FlatShader),
    Cylinder(CylinderShader<'a>),
    NormalMap(NormalMapShader<'a>),
}

/// Everything a sprite's shader is built from.
pub struct ShaderInputs<'a> {
    /// The mode already resolved for the asset (`Mode::for_asset`).
    pub mode: Mode,
    pub view: &'a crate::asset::View,
    pub facing: Facing,
    /// Scaled support radius and height, and the scale.
    pub radius: f32,
    pub height: f32,
    pub scale: f32,
    /// The object's own yaw (normal layers are in the object frame).
    pub yaw: f32,
    /// Lights relative to the support's base centre, and their colours.
    pub lights: &'a [ShadeLight],
    pub colors: &'a [glam::Vec3],
    pub ambient: f32,
    /// The support maps, for the modes that use them.
    pub maps: Option<&'a SupportMaps>,
    /// Skip lights where they provably add nothing (`RenderOptions::light_cull`; changes no
    /// value).
    pub cull_lights: bool,
    /// Shade runs in the AVX2 clone (`RenderOptions::avx2`, where the CPU has it; changes no
    /// value).
    pub avx2: bool,
}

impl<'a> SpriteShader<'a> {
    /// Builds the shader for a sprite; modes whose data is missing fall back to `cylinder`
    /// (with maps) or `flat` (without).
    pub fn new(i: ShaderInputs<'a>) -> SpriteShader<'a> {
        let flat = || SpriteShader::Flat(FlatShader::new(&i.facing, i.height, i.lights, i.ambient));
        match i.mode {
            Mode::Unshaded => SpriteShader::Unshaded(UnshadedShader),
            Mode::Flat => flat(),
            Mode::Cylinder | Mode::CylinderLiteral => match i.maps {
                Some(maps) => SpriteShader::Cylinder(CylinderShader {
                    maps,
                    facing: i.facing,
                    width: i.view.width,
                    spans: &i.view.spans,
                    colors: i.colors,
                    ambient: i.ambient,
                    cull_lights: i.cull_lights,
                    avx2: i.avx2,
                }),
                None => flat(),
            },
            // The image-only modes shade the layers of their derived asset (`SpriteAsset::
            // for_mode`) like `normalmap`; `hull-shadow` views come pre-shaded and without
            // layers from `crate::derive::prepare_view`, and pass through.
            Mode::HullShadow if i.view.normal.is_none() => SpriteShader::Unshaded(UnshadedShader),
            Mode::NormalMap | Mode::Silhouette | Mode::Hull | Mode::HullShadow => match (&i.view.normal, &i.view.depth)
            {
                (Some(n), Some(d)) => SpriteShader::NormalMap(NormalMapShader {
                    view: i.view,
                    normals: n,
                    depths: d,
                    facing: i.facing,
                    yaw: i.yaw,
                    radius: i.radius,
                    height: i.height,
                    scale: i.scale,
                    lights: i.lights,
                    ambient: i.ambient,
                    cull_lights: i.cull_lights,
                    avx2: i.avx2,
                }),
                _ => flat(),
            },
        }
    }
}

/// Shades a whole view into a linear image (top row first, straight alpha): the image the
/// model produces before compositing (`spritewalk shade`).
pub fn shade_view(shader: &SpriteShader, view: &crate::asset::View) -> crate::color::LinearImage {
    match shader {
        SpriteShader::Unshaded(s) => shade_all(s, view),
        SpriteShader::Flat(s) => shade_all(s, view),
        SpriteShader::Cylinder(s) => shade_all(s, view),
        SpriteShader::NormalMap(s) => shade_all(s, view),
    }
}

fn shade_all<S: Shader>(shader: &S, view: &crate::asset::View) -> crate::color::LinearImage {
    let mut out = crate::color::LinearImage::new(view.width, view.height);
    let mut col = S::Column::default();
    for c in 0..view.width {
        let Some(span) = view.spans[c] else { continue };
        shader.column(c, &mut col);
        for r in span.y1 as usize..=span.y2 as usize {
            let a = view.albedo[view.idx(c, r)];
            if a[3] > 0.0 {
                let rgb = shader.pixel(&col, r, a);
                out.set(c, view.height - 1 - r, [rgb[0], rgb[1], rgb[2], a[3]]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in Mode::ALL {
            assert_eq!(Mode::from_name(m.name()), Some(m));
        }
        assert_eq!(Mode::from_name("phong"), None);
        assert_eq!(Mode::default(), Mode::Cylinder);
    }
}
