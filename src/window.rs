//! The windowed walkthrough. Being built: see issue 6.

use crate::error::{Error, Result};

/// Opens the window on `scene`.
pub fn run(_scene: &crate::scene::Scene, _args: &crate::cli::WalkArgs) -> Result<()> {
    Err(Error::Other("the window is not built yet".into()))
}
