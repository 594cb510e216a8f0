//! Scene loading (SPEC §2): the TOML scene file, validated, with its assets and groves expanded.
//!
//! Input: a scene file path. Output: a `Scene` with every number checked (finite, in range),
//! relative paths resolved against the scene file, each sprite asset loaded once and every
//! `[[grove]]` expanded deterministically from its seed. Errors name file, line and column.

use crate::asset::SpriteAsset;
use crate::background::{Panorama, TiledTexture};
use crate::error::{show_number, Error, Result};
use crate::shade::Mode;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use toml::Spanned;

/// Most sprites a scene may hold in all (groves included): beyond this the frame state alone
/// would not fit in memory on the machines this is built for.
pub const MAX_SPRITES: usize = 2_000_000;
/// Most lights a scene may hold.
pub const MAX_LIGHTS: usize = 1024;
/// Largest output size on either axis.
pub const MAX_OUTPUT_SIDE: u32 = 16384;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    camera: Spanned<CameraDef>,
    output: Option<Spanned<OutputDef>>,
    panorama: Option<Spanned<PanoramaDef>>,
    ground: Option<Spanned<GroundDef>>,
    shading: Option<Spanned<ShadingDef>>,
    #[serde(default)]
    light: Vec<Spanned<LightDef>>,
    #[serde(default)]
    sprite: Vec<Spanned<SpriteDef>>,
    #[serde(default)]
    grove: Vec<Spanned<GroveDef>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraDef {
    #[serde(deserialize_with = "exact")]
    position: [f64; 2],
    #[serde(default = "default_eye")]
    eye_height: f64,
    #[serde(default)]
    yaw_deg: f64,
    #[serde(default = "default_hfov")]
    hfov_deg: f64,
}

fn default_eye() -> f64 {
    1.6
}
fn default_hfov() -> f64 {
    70.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputDef {
    width: u32,
    height: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PanoramaDef {
    image: String,
    #[serde(default = "half")]
    horizon: f64,
    #[serde(default = "default_vfov")]
    vfov_deg: f64,
}

fn half() -> f64 {
    0.5
}
fn default_vfov() -> f64 {
    90.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GroundDef {
    image: Option<String>,
    #[serde(default = "default_tile")]
    tile: f64,
    #[serde(default, deserialize_with = "exact_opt")]
    color: Option<[f64; 3]>,
}

fn default_tile() -> f64 {
    4.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ShadingDef {
    #[serde(default = "default_mode")]
    mode: String,
    #[serde(default = "default_ambient")]
    ambient: f64,
}

fn default_mode() -> String {
    Mode::default().name().to_string()
}
fn default_ambient() -> f64 {
    0.15
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LightDef {
    #[serde(deserialize_with = "exact")]
    position: [f64; 3],
    intensity: f64,
    #[serde(default, deserialize_with = "exact_opt")]
    color: Option<[f64; 3]>,
    falloff: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpriteDef {
    asset: String,
    #[serde(deserialize_with = "exact")]
    position: [f64; 2],
    #[serde(default)]
    yaw_deg: f64,
    #[serde(default = "one")]
    scale: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GroveDef {
    asset: String,
    count: u64,
    #[serde(deserialize_with = "exact")]
    area: [f64; 4],
    #[serde(default)]
    seed: u64,
    #[serde(default, deserialize_with = "exact_opt")]
    scale: Option<[f64; 2]>,
}

/// `[f64; N]` from a TOML array of exactly N numbers. toml's deserializer leaves the elements
/// past N unread, so `position = [1.0, 2.0, 3.0]` for an (x, z) pair would silently drop one.
pub(crate) fn exact<'de, D: serde::Deserializer<'de>, const N: usize>(d: D) -> std::result::Result<[f64; N], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    let n = v.len();
    v.try_into().map_err(|_| serde::de::Error::invalid_length(n, &format!("an array of {N} numbers").as_str()))
}

/// `exact` for an optional key (with `#[serde(default)]`).
pub(crate) fn exact_opt<'de, D: serde::Deserializer<'de>, const N: usize>(
    d: D,
) -> std::result::Result<Option<[f64; N]>, D::Error> {
    exact(d).map(Some)
}

/// How a light's intensity falls off with distance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Falloff {
    /// The paper's model: the light vector's length is the intensity, whatever the distance.
    #[default]
    None,
    /// Physical point light: intensity / distance².
    InverseSquare,
}

/// A point light in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    pub position: glam::DVec3,
    pub intensity: f32,
    pub color: glam::Vec3,
    pub falloff: Falloff,
}

/// Where the camera starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraStart {
    /// x, z on the ground.
    pub position: glam::DVec2,
    pub eye_height: f64,
    pub yaw_deg: f64,
    pub hfov_deg: f64,
}

/// One placed sprite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpriteInstance {
    /// Index into `Scene::assets`.
    pub asset: usize,
    /// x, z of the base centre.
    pub position: glam::DVec2,
    /// The object's own rotation, radians, positive turns left (counter-clockwise from above).
    pub yaw: f64,
    pub scale: f64,
}

/// Shading settings of a scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shading {
    pub mode: Mode,
    pub ambient: f32,
}

impl Default for Shading {
    fn default() -> Self {
        Shading { mode: Mode::default(), ambient: 0.15 }
    }
}

/// A loaded, validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub path: PathBuf,
    pub camera: CameraStart,
    pub width: u32,
    pub height: u32,
    pub panorama: Option<Arc<Panorama>>,
    pub ground: Option<Arc<TiledTexture>>,
    /// Ground colour (sRGB-encoded 0..1) when there is no ground texture.
    pub ground_color: [f32; 3],
    pub shading: Shading,
    pub lights: Vec<Light>,
    pub assets: Vec<Arc<SpriteAsset>>,
    pub sprites: Vec<SpriteInstance>,
    /// Notes for the user (missing optional layers, ...), printed once by the CLI.
    pub notes: Vec<String>,
}

/// Line and column (1-based) of byte `offset` in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The line (1-based) of `key = ...` in the table whose contents start on line `table`: that
/// line itself (an inline table, or a table's first key), or a later line that starts with
/// the key, before the next table's header. `None` where the key is not written plainly
/// (quoted, dotted, or left to its default).
pub fn key_line(text: &str, table: usize, key: &str) -> Option<usize> {
    let assigns = |s: &str| s.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('='));
    let mut lines = text.lines().enumerate().skip(table.saturating_sub(1));
    let (i, first) = lines.next()?;
    // On the table's own line: `key =` after a `{`, a `,` or the line's start.
    let on_first = first.match_indices(key).any(|(at, _)| {
        let before = first[..at].trim_end();
        (before.is_empty() || before.ends_with('{') || before.ends_with(',')) && assigns(&first[at..])
    });
    if on_first {
        return Some(i + 1);
    }
    for (i, line) in lines {
        let line = line.trim_start();
        if is_table_header(line) {
            return None;
        }
        if assigns(line) {
            return Some(i + 1);
        }
    }
    None
}

/// Whether a (left-trimmed) line is a table header, `[name]` or `[[name]]` (a row of a
/// multi-line array, `[1.0, 2.0],`, is not).
fn is_table_header(line: &str) -> bool {
    let line = line.split('#').next().unwrap_or("").trim_end();
    let name = line.trim_start_matches('[').trim_end_matches(']');
    line.starts_with('[')
        && line.ends_with(']')
        && !name.is_empty()
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.\" ".contains(c))
        && name.chars().any(|c| c.is_ascii_alphabetic())
}

/// Parses a TOML document into `T`, mapping errors to file:line:column.
pub fn parse_toml<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        // Quote the offending line: toml's messages name the type, not the key.
        let src = text.lines().nth(line - 1).unwrap_or("").trim();
        let message = match src.len() {
            1..=80 => format!("{} (in `{src}`)", e.message().trim()),
            _ => e.message().trim().to_string(),
        };
        Error::Parse { path: path.to_path_buf(), line, column, message }
    })
}

/// Reads a text file with a size bound (a scene or sprite.toml is never megabytes).
pub fn read_text(path: &Path) -> Result<String> {
    const MAX: u64 = 16 << 20;
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.len() > MAX {
        return Err(Error::invalid(
            path,
            format!("file is {} bytes, more than the {MAX} a text file may have", meta.len()),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        // At the line of the first bad byte.
        let at = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        Error::Invalid { path: path.to_path_buf(), line: Some(line), message: format!("not UTF-8 text: {e}") }
    })
}

/// Checks values of one table; errors carry the line of the key, or of the table.
struct Checker<'a> {
    path: &'a Path,
    text: &'a str,
    /// Where the table starts (a byte offset): its line is counted only for an error, since
    /// counting it for every table made a scene of many tables load in quadratic time.
    start: usize,
    what: String,
}

impl Checker<'_> {
    /// An error about the table's `key`, at the key's line where it can be found
    /// (`key_line`), else at the table's line.
    fn err(&self, key: &str, message: String) -> Error {
        let line = Some(self.line_of(key));
        Error::Invalid { path: self.path.to_path_buf(), line, message: format!("{}: {message}", self.what) }
    }

    /// The line of the table's `key` (`key_line`), or the table's own where it is not found.
    fn line_of(&self, key: &str) -> usize {
        let line = line_col(self.text, self.start).0;
        key_line(self.text, line, key).unwrap_or(line)
    }

    /// `r`, its error (from a file the table's `key` names) told where the scene names it.
    fn referred<T>(&self, key: &str, r: Result<T>) -> Result<T> {
        r.map_err(|e| Error::Referenced {
            path: self.path.to_path_buf(),
            line: Some(self.line_of(key)),
            what: format!("{} `{key}`", self.what),
            source: Box::new(e),
        })
    }

    fn finite(&self, key: &str, v: f64) -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(key, format!("`{key}` must be a finite number, got {}", show_number(v))))
        }
    }

    fn range(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<f64> {
        let v = self.finite(key, v)?;
        if v >= lo && v <= hi {
            Ok(v)
        } else {
            Err(self.err(key, format!("`{key}` must be in {lo}..={hi}, got {}", show_number(v))))
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<f64> {
        let v = self.finite(key, v)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("`{key}` must be greater than 0, got {}", show_number(v))))
        }
    }

    fn colour(&self, key: &str, c: [f64; 3]) -> Result<glam::Vec3> {
        for v in c {
            self.range(key, v, 0.0, 1e6)?;
        }
        Ok(glam::Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32))
    }

    fn file(&self, rel: &str) -> PathBuf {
        let base = self.path.parent().unwrap_or(Path::new("."));
        base.join(rel)
    }

    fn at<T>(&mut self, s: &Spanned<T>, what: String) -> &mut Self {
        self.start = s.span().start;
        self.what = what;
        self
    }
}

/// Loads and validates a scene file and everything it references.
pub fn load(path: &Path) -> Result<Scene> {
    let text = read_text(path)?;
    let file: SceneFile = parse_toml(path, &text)?;
    let mut ck = Checker { path, text: &text, start: 0, what: String::new() };
    let camera = check_camera(ck.at(&file.camera, "[camera]".into()), file.camera.get_ref())?;
    let (width, height) = match &file.output {
        Some(o) => check_output(ck.at(o, "[output]".into()), o.get_ref())?,
        None => (1280, 720),
    };
    let panorama = match &file.panorama {
        Some(p) => Some(Arc::new(check_panorama(ck.at(p, "[panorama]".into()), p.get_ref())?)),
        None => None,
    };
    let (ground, ground_color) = match &file.ground {
        Some(g) => check_ground(ck.at(g, "[ground]".into()), g.get_ref())?,
        None => (None, DEFAULT_GROUND),
    };
    let shading = match &file.shading {
        Some(s) => check_shading(ck.at(s, "[shading]".into()), s.get_ref())?,
        None => Shading::default(),
    };
    let lights = check_lights(&mut ck, &file.light)?;
    let mut assets = AssetTable::default();
    let mut sprites = Vec::new();
    for (i, s) in file.sprite.iter().enumerate() {
        let inst = check_sprite(ck.at(s, format!("[[sprite]] #{}", i + 1)), s.get_ref(), &mut assets)?;
        sprites.push(inst);
    }
    for (i, g) in file.grove.iter().enumerate() {
        check_grove(ck.at(g, format!("[[grove]] #{}", i + 1)), g.get_ref(), &mut assets, &mut sprites)?;
    }
    let mut notes = assets.notes();
    if !shading.mode.layers_available(&assets.list) {
        notes.push(format!(
            "shading mode `{}` needs layers some sprites lack: those fall back as `spritewalk modes` says",
            shading.mode.name()
        ));
    }
    Ok(Scene {
        path: path.to_path_buf(),
        camera,
        width,
        height,
        panorama,
        ground,
        ground_color,
        shading,
        lights,
        assets: assets.list,
        sprites,
        notes,
    })
}

/// A pale earth colour for scenes without a ground texture (sRGB-encoded).
pub const DEFAULT_GROUND: [f32; 3] = [0.42, 0.40, 0.33];

fn check_camera(ck: &mut Checker, c: &CameraDef) -> Result<CameraStart> {
    Ok(CameraStart {
        position: glam::DVec2::new(
            ck.range("position", c.position[0], -1e9, 1e9)?,
            ck.range("position", c.position[1], -1e9, 1e9)?,
        ),
        eye_height: ck.range("eye_height", c.eye_height, 1e-3, 1e4)?,
        yaw_deg: ck.range("yaw_deg", c.yaw_deg, -1e6, 1e6)?,
        hfov_deg: ck.range("hfov_deg", c.hfov_deg, 1.0, 179.0)?,
    })
}

fn check_output(ck: &mut Checker, o: &OutputDef) -> Result<(u32, u32)> {
    for (k, v) in [("width", o.width), ("height", o.height)] {
        if v == 0 || v > MAX_OUTPUT_SIDE {
            return Err(ck.err(k, format!("`{k}` must be in 1..={MAX_OUTPUT_SIDE}, got {v}")));
        }
    }
    Ok((o.width, o.height))
}

fn check_panorama(ck: &mut Checker, p: &PanoramaDef) -> Result<Panorama> {
    let horizon = ck.range("horizon", p.horizon, 0.0, 1.0)?;
    let vfov = ck.range("vfov_deg", p.vfov_deg, 1.0, 179.0)?;
    ck.referred("image", Panorama::load(&ck.file(&p.image), horizon as f32, vfov.to_radians() as f32))
}

fn check_ground(ck: &mut Checker, g: &GroundDef) -> Result<(Option<Arc<TiledTexture>>, [f32; 3])> {
    let tile = ck.range("tile", g.tile, 1e-3, 1e6)?;
    let color = match g.color {
        Some(c) => {
            let c = ck.colour("color", c)?;
            [c.x.min(1.0), c.y.min(1.0), c.z.min(1.0)]
        }
        None => DEFAULT_GROUND,
    };
    let tex = match &g.image {
        Some(img) => Some(Arc::new(ck.referred("image", TiledTexture::load(&ck.file(img), tile as f32))?)),
        None => None,
    };
    Ok((tex, color))
}

fn check_shading(ck: &mut Checker, s: &ShadingDef) -> Result<Shading> {
    let mode = Mode::from_name(&s.mode).ok_or_else(|| {
        ck.err("mode", format!("unknown shading mode `{}`; expected one of: {}", s.mode, Mode::names().join(", ")))
    })?;
    let ambient = ck.range("ambient", s.ambient, 0.0, 1e3)? as f32;
    Ok(Shading { mode, ambient })
}

fn check_lights(ck: &mut Checker, lights: &[Spanned<LightDef>]) -> Result<Vec<Light>> {
    if lights.len() > MAX_LIGHTS {
        return Err(Error::invalid(ck.path, format!("{} lights; at most {MAX_LIGHTS} are allowed", lights.len())));
    }
    let mut out = Vec::with_capacity(lights.len());
    for (i, l) in lights.iter().enumerate() {
        let ck = ck.at(l, format!("[[light]] #{}", i + 1));
        let d = l.get_ref();
        let mut p = [0.0; 3];
        for (k, v) in p.iter_mut().zip(d.position) {
            *k = ck.range("position", v, -1e9, 1e9)?;
        }
        let falloff = match d.falloff.as_deref() {
            None | Some("none") => Falloff::None,
            Some("inverse_square") => Falloff::InverseSquare,
            Some(other) => {
                return Err(ck.err("falloff", format!("unknown falloff `{other}`; expected `none` or `inverse_square`")))
            }
        };
        out.push(Light {
            position: glam::DVec3::from_array(p),
            intensity: ck.range("intensity", d.intensity, 0.0, 1e9)? as f32,
            color: ck.colour("color", d.color.unwrap_or([1.0; 3]))?,
            falloff,
        });
    }
    Ok(out)
}

fn check_sprite(ck: &mut Checker, s: &SpriteDef, assets: &mut AssetTable) -> Result<SpriteInstance> {
    let position = glam::DVec2::new(
        ck.range("position", s.position[0], -1e9, 1e9)?,
        ck.range("position", s.position[1], -1e9, 1e9)?,
    );
    let yaw = ck.range("yaw_deg", s.yaw_deg, -1e6, 1e6)?.to_radians();
    let scale = ck.range("scale", s.scale, 1e-6, 1e6)?;
    if scale <= 0.0 {
        return Err(ck.err("scale", "`scale` must be greater than 0".into()));
    }
    let asset = ck.referred("asset", assets.get(&ck.file(&s.asset)))?;
    Ok(SpriteInstance { asset, position, yaw, scale })
}

fn check_grove(
    ck: &mut Checker,
    g: &GroveDef,
    assets: &mut AssetTable,
    sprites: &mut Vec<SpriteInstance>,
) -> Result<()> {
    let room = MAX_SPRITES.saturating_sub(sprites.len()) as u64;
    if g.count > room {
        return Err(ck.err(
            "count",
            format!(
                "`count` = {} would exceed the limit of {MAX_SPRITES} sprites in a scene ({} before this grove)",
                g.count,
                sprites.len()
            ),
        ));
    }
    let mut a = [0.0; 4];
    for (k, v) in a.iter_mut().zip(g.area) {
        *k = ck.range("area", v, -1e9, 1e9)?;
    }
    if a[0] > a[2] || a[1] > a[3] {
        return Err(ck.err("area", format!("`area` = [x0, z0, x1, z1] needs x0 <= x1 and z0 <= z1, got {:?}", g.area)));
    }
    let [s0, s1] = g.scale.unwrap_or([1.0, 1.0]);
    let (s0, s1) = (ck.positive("scale", s0)?, ck.positive("scale", s1)?);
    if s0 > s1 || s1 > 1e6 {
        return Err(ck.err("scale", format!("`scale` = [min, max] needs 0 < min <= max <= 1e6, got [{s0}, {s1}]")));
    }
    let asset = ck.referred("asset", assets.get(&ck.file(&g.asset)))?;
    let mut rng = SplitMix64(g.seed);
    for _ in 0..g.count {
        let x = a[0] + (a[2] - a[0]) * rng.unit();
        let z = a[1] + (a[3] - a[1]) * rng.unit();
        let yaw = std::f64::consts::TAU * rng.unit();
        let scale = s0 + (s1 - s0) * rng.unit();
        sprites.push(SpriteInstance { asset, position: glam::DVec2::new(x, z), yaw, scale });
    }
    Ok(())
}

/// Loads each asset folder once, however many sprites use it.
#[derive(Default)]
struct AssetTable {
    by_path: BTreeMap<PathBuf, usize>,
    list: Vec<Arc<SpriteAsset>>,
}

impl AssetTable {
    fn get(&mut self, dir: &Path) -> Result<usize> {
        let key = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
        if let Some(&i) = self.by_path.get(&key) {
            return Ok(i);
        }
        let asset = SpriteAsset::load(dir)?;
        self.list.push(Arc::new(asset));
        self.by_path.insert(key, self.list.len() - 1);
        Ok(self.list.len() - 1)
    }

    fn notes(&self) -> Vec<String> {
        self.list.iter().flat_map(|a| a.notes.iter().cloned()).collect()
    }
}

/// The SplitMix64 generator: tiny, deterministic, good enough to scatter a grove.
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

impl Scene {
    /// A scene with no sprites, no lights, no textures: sky and plain ground.
    pub fn empty(width: u32, height: u32) -> Scene {
        Scene {
            path: PathBuf::from("<empty>"),
            camera: CameraStart { position: glam::DVec2::ZERO, eye_height: 1.6, yaw_deg: 0.0, hfov_deg: 70.0 },
            width,
            height,
            panorama: None,
            ground: None,
            ground_color: DEFAULT_GROUND,
            shading: Shading::default(),
            lights: Vec::new(),
            assets: Vec::new(),
            sprites: Vec::new(),
            notes: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_line_finds_the_key_in_its_table() {
        let t = "[camera]\nyaw_deg = 1\nposition = [\n  [1.0, 2.0],\n]\neye_height = 2\n\n[[light]]\nintensity = 3\n";
        assert_eq!(key_line(t, 1, "position"), Some(3));
        assert_eq!(key_line(t, 1, "eye_height"), Some(6), "past a multi-line array's rows");
        assert_eq!(key_line(t, 1, "deg"), None, "a key's tail is not the key");
        assert_eq!(key_line(t, 1, "intensity"), None, "not past the next table's header");
        assert_eq!(key_line(t, 8, "intensity"), Some(9));
        let inline = "camera = { position = [0, 0], eye_height = 1 }\n";
        assert_eq!(key_line(inline, 1, "eye_height"), Some(1));
        assert_eq!(key_line(inline, 1, "height"), None);
    }

    /// A bad value's error names the line of its key, not only its table's.
    #[test]
    fn value_errors_name_the_keys_line() {
        let dir = std::env::temp_dir().join(format!("spritewalk-keyline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.toml");
        let text = "# c\n[camera]\nposition = [0.0, 0.0]\nyaw_deg = 0.0\nhfov_deg = 70.0\neye_height = -1.0\n";
        std::fs::write(&path, text).unwrap();
        let Err(e) = load(&path) else { panic!("a negative eye height is refused") };
        let e = e.to_string();
        assert!(e.contains("s.toml:6:") && e.contains("eye_height"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn line_col_counts_from_one() {
        let t = "a = 1\nbb = 2\n";
        assert_eq!(line_col(t, 0), (1, 1));
        assert_eq!(line_col(t, 6), (2, 1));
        assert_eq!(line_col(t, 9), (2, 4));
    }

    #[test]
    fn splitmix_is_deterministic_and_uniform() {
        let mut a = SplitMix64(7);
        let mut b = SplitMix64(7);
        let xs: Vec<f64> = (0..10_000).map(|_| a.unit()).collect();
        assert!(xs.iter().all(|&x| x == b.unit() && (0.0..1.0).contains(&x)));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.01);
    }
}
