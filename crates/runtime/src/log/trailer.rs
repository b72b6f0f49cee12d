//! The end-of-run trailer record: the loop's statistics and the recorder's own counts.

use crate::stats::StatsSummary;
use serde::{Deserialize, Serialize};

/// Written once, after the last frame, when a run ends cleanly. A log cut off (crash, SIGKILL,
/// power loss) has no trailer; its frames are still readable.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Trailer {
    /// The loop's statistics, when the recorder was given them.
    pub stats: Option<StatsSummary>,
    /// Frames the writer wrote.
    pub frames_written: u64,
    /// Frames the loop could not queue (the queue was full or the writer had failed).
    pub frames_dropped: u64,
}
