//! spritewalk: a fully-CPU renderer and walkthrough of image-based scenes.
pub mod color;
pub mod error;
pub mod bake;
