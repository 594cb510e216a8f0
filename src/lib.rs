//! spritewalk: a fully-CPU renderer and walkthrough of image-based scenes — a 360° panorama,
//! a ground plane and many alpha-masked billboards, each an object kept as reference views
//! around its vertical axis, interpolated by view morphing and relit by the cylindrical
//! shading support of Clua, Dreux and Feijó.
//!
//! The path of a frame, one module per stage:
//!
//! 1. [`scene`] loads and validates the scene file; [`asset`] the sprite assets (views,
//!    spans, mip chains).
//! 2. [`camera`] turns the walker's position and yaw into a [`camera::Projection`].
//! 3. [`cull`] turns each sprite into a camera-facing [`cull::Billboard`] or drops it.
//! 4. [`occlusion`] skips the sprites that nearer ones, by their solid runs, will hide entirely.
//! 5. [`morph`] picks (or morphs) the view for the sprite's viewing yaw; under a morph
//!    budget (the walkthrough's), [`budget`] picks which fresh morphs a frame makes and
//!    what stands in for the others.
//! 6. [`shade`] relights the view: the paper's model (eq. 1–7) and the comparison modes.
//! 7. [`raster`] composites the shaded sprites front to back into column strips.
//! 8. [`background`] fills what the sprites left uncovered: panorama and ground.
//! 9. [`frame`] runs the stages, in depth-ordered batches, and writes a tiny-skia pixmap.
//!
//! Around it: [`bake`] (ray-cast objects, textures and the lit truth), [`color`], [`error`],
//! [`rowbits`] (a bit per row of a column: what is opaque), [`num`] (float-to-index
//! conversions that vectorise), [`simd`] (the hot loops' AVX2 clone, chosen at run time).
//! The walkthrough: [`walk`] (input to camera, lights, options; collision), [`hud`] (overlays),
//! [`script`] (scripted input timelines), `window` (the minifb window, feature `window`).
//!
//! ```
//! use spritewalk::{camera::Camera, frame::Renderer, scene::Scene};
//! let scene = Scene::empty(64, 48);
//! let camera = Camera::from_start(&scene.camera);
//! let frame = Renderer::new(&scene).render(&scene, &camera, 64, 48);
//! assert_eq!(frame.width(), 64);
//! ```

// `!(x > 0.0)` is how NaN is rejected along with the out-of-range values throughout.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod asset;
pub mod background;
pub mod bake;
pub mod budget;
pub mod camera;
pub mod cli;
pub mod color;
pub mod cull;
pub mod derive;
pub mod error;
pub mod frame;
pub mod hud;
pub mod morph;
pub mod num;
pub mod occlusion;
pub mod raster;
pub mod rowbits;
pub mod scene;
pub mod script;
pub mod shade;
pub mod simd;
pub mod timedemo;
pub mod tradeoff;
pub mod walk;
#[cfg(feature = "window")]
pub mod window;

pub use error::{Error, Result};
