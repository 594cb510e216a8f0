//! The bake stage: a deterministic ray caster over analytic built-in objects (SPEC §2, §6).
//!
//! Input: an object name (column, tree, statue, sphere; or the textures panorama, ground),
//! an output path, a number of views and a width. Output: a sprite asset folder
//! (`sprite.toml`, per view albedo/normal/depth PNGs), or one texture PNG. The same module
//! gives the lit ground truth (`render_truth`) that `tradeoff` compares the shading modes to.

pub mod noise;
pub mod objects;
pub mod raycast;
pub mod textures;
pub mod view;

pub use objects::{Hit, Material, Model, Object, Prim};
pub use textures::{ground, panorama};
pub use view::{raycast_model, raycast_view, render_truth, truth_model, view_height, TruthLight, ViewLayers};

use crate::color::{linear_to_srgb, to_u8};
use crate::error::{Error, Result};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use std::path::Path;

/// Default number of reference views of a baked sprite.
pub const DEFAULT_VIEWS: usize = 16;
/// Default width of a baked sprite view, in pixels.
pub const DEFAULT_SPRITE_WIDTH: usize = 256;
/// Default width of the panorama (its height is a quarter of it).
pub const DEFAULT_PANORAMA_WIDTH: usize = 4096;
/// Default size of the square ground tile.
pub const DEFAULT_GROUND_SIZE: usize = 512;
/// Supersampling of the baked views: ss×ss regular subsamples per pixel.
pub const BAKE_SUPERSAMPLING: usize = 4;
/// Largest accepted number of views.
pub const MAX_VIEWS: usize = 1024;
/// Largest accepted width.
pub const MAX_WIDTH: usize = 4096;

/// Every name `bake` accepts, objects first.
pub const BAKE_NAMES: [&str; 6] = ["column", "tree", "statue", "sphere", "panorama", "ground"];

/// The default `--width` for a bake target: 4096 for the panorama, 512 for the ground,
/// 256 for the sprites.
pub fn default_width(object: &str) -> usize {
    match object {
        "panorama" => DEFAULT_PANORAMA_WIDTH,
        "ground" => DEFAULT_GROUND_SIZE,
        _ => DEFAULT_SPRITE_WIDTH,
    }
}

/// A depth in `range` to its 16-bit code: linear from range[0] → 0 to range[1] → 65535,
/// clamped (SPEC §2).
pub fn encode_depth(depth: f32, range: [f32; 2]) -> u16 {
    let f = ((depth - range[0]) / (range[1] - range[0])).clamp(0.0, 1.0);
    if f.is_nan() {
        return 0;
    }
    (f * 65535.0).round() as u16
}

/// A 16-bit depth code back to the depth in `range`.
pub fn decode_depth(code: u16, range: [f32; 2]) -> f32 {
    range[0] + (range[1] - range[0]) * (code as f32 / 65535.0)
}

fn write_png(path: &Path, bytes: &[u8], w: usize, h: usize, color: ExtendedColorType) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    // Best compression: the sprite PNGs are committed, and encoding is cheap next to casting.
    let enc = PngEncoder::new_with_quality(std::io::BufWriter::new(file), CompressionType::Best, FilterType::Adaptive);
    enc.write_image(bytes, w as u32, h as u32, color).map_err(|e| match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => Error::Other(format!("{}: {other}", path.display())),
    })
}

/// Albedo RGBA8: sRGB-encoded rgb, straight coverage alpha, rgb 0 where alpha is 0.
fn albedo_bytes(v: &ViewLayers) -> Vec<u8> {
    v.albedo
        .data
        .iter()
        .flat_map(|p| {
            let a = to_u8(p[3]);
            if a == 0 {
                [0; 4]
            } else {
                let e = |c: f32| to_u8(linear_to_srgb(c));
                [e(p[0]), e(p[1]), e(p[2]), a]
            }
        })
        .collect()
}

/// Normal RGBA8: rgb = n·0.5 + 0.5 (object frame), A = coverage.
fn normal_bytes(v: &ViewLayers) -> Vec<u8> {
    v.normal
        .iter()
        .zip(&v.albedo.data)
        .flat_map(|(n, p)| {
            let e = |c: f32| to_u8(c * 0.5 + 0.5);
            [e(n[0]), e(n[1]), e(n[2]), to_u8(p[3])]
        })
        .collect()
}

/// Depth as 16-bit grey in native byte order (the encoder writes PNG's big-endian).
fn depth_bytes(v: &ViewLayers, range: [f32; 2]) -> Vec<u8> {
    v.depth
        .iter()
        .zip(&v.albedo.data)
        .flat_map(|(&d, p)| {
            let code = if p[3] > 0.0 { encode_depth(d, range) } else { 0 };
            code.to_ne_bytes()
        })
        .collect()
}

/// The `sprite.toml` of a baked asset (SPEC §2).
pub fn sprite_toml(obj: Object, views: usize) -> String {
    let (r, h) = (obj.radius(), obj.height());
    format!(
        "# baked by `spritewalk bake {name}`\n\
         radius = {r:?}\nheight = {h:?}\nviews = {views}\n\
         albedo = \"albedo_{{k:02}}.png\"\n\
         normal = \"normal_{{k:02}}.png\"\n\
         depth = \"depth_{{k:02}}.png\"\n\
         depth_range = [{lo:?}, {r:?}]\n",
        name = obj.name(),
        lo = -r,
    )
}

/// `--views` and `--width` within their bounds (`Error::Usage` otherwise).
pub fn check_sizes(views: usize, width: usize) -> Result<()> {
    if !(1..=MAX_VIEWS).contains(&views) {
        return Err(Error::Usage(format!("--views must be 1..={MAX_VIEWS}, got {views}")));
    }
    if !(1..=MAX_WIDTH).contains(&width) {
        return Err(Error::Usage(format!("--width must be 1..={MAX_WIDTH}, got {width}")));
    }
    Ok(())
}

/// Ray-casts `obj` into the sprite asset folder `out` (created if missing): `sprite.toml`
/// and, per view k at yaw 2πk/K, `albedo_KK.png`, `normal_KK.png`, `depth_KK.png`, each
/// `width` × round(W·H/(2R)) pixels, 4×4 supersampled. Same bytes on every run.
pub fn bake_asset(obj: Object, out: &Path, views: usize, width: usize) -> Result<()> {
    check_sizes(views, width)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let (r, h) = (obj.radius(), obj.height());
    let height = view_height(r, h, width);
    let range = [-r, r];
    for k in 0..views {
        eprintln!("baking {}: view {}/{}", obj.name(), k + 1, views);
        let yaw = std::f64::consts::TAU * k as f64 / views as f64;
        let v = raycast_model(obj.model(), yaw, width, height, BAKE_SUPERSAMPLING);
        let name = |layer: &str| out.join(format!("{layer}_{k:02}.png"));
        write_png(&name("albedo"), &albedo_bytes(&v), width, height, ExtendedColorType::Rgba8)?;
        write_png(&name("normal"), &normal_bytes(&v), width, height, ExtendedColorType::Rgba8)?;
        write_png(&name("depth"), &depth_bytes(&v, range), width, height, ExtendedColorType::L16)?;
    }
    let toml_path = out.join("sprite.toml");
    std::fs::write(&toml_path, sprite_toml(obj, views)).map_err(|e| Error::io(&toml_path, e))
}

fn write_texture(img: &image::RgbaImage, out: &Path) -> Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (w, h) = (img.width() as usize, img.height() as usize);
    write_png(out, img.as_raw(), w, h, ExtendedColorType::Rgba8)
}

/// `spritewalk bake OBJECT --out OUT [--views K] [--width W]`: a sprite asset folder for the
/// objects; for `panorama` the PNG file `out` of W × W/4 pixels, for `ground` the PNG file
/// `out` of W × W pixels (see `default_width`). Unknown names and out-of-range sizes
/// (views 1..=1024, width 1..=4096) are `Error::Usage`.
pub fn bake_cli(object: &str, out: &Path, views: usize, width: usize) -> Result<()> {
    check_sizes(views, width)?;
    match object {
        "panorama" => {
            eprintln!("baking panorama: {}x{}", width, (width / 4).max(1));
            write_texture(&panorama(width, (width / 4).max(1)), out)
        }
        "ground" => {
            eprintln!("baking ground: {width}x{width}");
            write_texture(&ground(width), out)
        }
        name => match Object::from_name(name) {
            Some(obj) => bake_asset(obj, out, views, width),
            None => Err(Error::Usage(format!("unknown object `{name}`: expected one of {}", BAKE_NAMES.join(", ")))),
        },
    }
}

/// Bakes every committed asset under `root` (the repository's `assets/`):
/// `sprites/{column,tree,statue,sphere}/` (16 views, 256 wide), `panoramas/hills.png`
/// (4096×1024) and `ground/grass.png` (512×512).
pub fn bake_all_assets(root: &Path) -> Result<()> {
    for obj in Object::ALL {
        let dir = root.join("sprites").join(obj.name());
        bake_asset(obj, &dir, DEFAULT_VIEWS, DEFAULT_SPRITE_WIDTH)?;
    }
    bake_cli("panorama", &root.join("panoramas").join("hills.png"), 1, DEFAULT_PANORAMA_WIDTH)?;
    bake_cli("ground", &root.join("ground").join("grass.png"), 1, DEFAULT_GROUND_SIZE)
}
