//! The run-time-against-error report (SPEC §6). Being built: see issue 5.

use crate::error::{Error, Result};

/// Writes the report into `out`.
pub fn run(_out: &std::path::Path, _quick: bool) -> Result<()> {
    Err(Error::Other("the trade-off report is not built yet".into()))
}
