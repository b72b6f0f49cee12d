//! What a viewer sees of the cell: the channels ([`channels`]), the messages a frame becomes
//! ([`encode`]), and the live server that streams them over the Foxglove WebSocket protocol while
//! the loop runs ([`live`]). The MCAP export (`crate::export::mcap`) writes the same channels to
//! a file. docs/viewing.md describes the panels and how to open a log or connect live.

pub mod channels;
pub mod encode;
pub mod live;

pub use channels::{Channel, ChannelSpec};
pub use encode::{FrameEncoder, Message, VizOptions};
pub use live::{LiveOptions, LiveServer, LiveSink, LiveStats, LiveTap};

use reprise_hal::Vec3;

/// Errors building the viewer's messages or serving them.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// An option is out of range.
    #[error("viewer option {0}")]
    Option(String),
    /// The plate description is unusable.
    #[error("plate: {0}")]
    Plate(String),
    /// The log header's configuration cannot be used.
    #[error("log header: {0}")]
    Header(String),
    /// The skill cannot be stepped.
    #[error("skill: {0}")]
    Skill(String),
    /// Encoding a message failed.
    #[error("cannot encode a message: {0}")]
    Encode(String),
    /// The live server's address is refused.
    #[error("live view address {0}")]
    Address(String),
    /// The live server could not start.
    #[error("live view: {0}")]
    Io(#[from] std::io::Error),
}

/// The plate and its holes as drawn (slave base frame, y up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plate {
    /// Centre of the plate's top face, m.
    pub top_centre_m: Vec3,
    /// Thickness, m.
    pub thickness_m: f64,
    /// Half the plate's side in x and z, m.
    pub half_size_m: f64,
    /// Centres of the holes on the top face, m.
    pub hole_centres_m: [Vec3; 4],
    /// Hole radius, m.
    pub hole_radius_m: f64,
    /// Hole depth, m.
    pub hole_depth_m: f64,
    /// Peg radius, m.
    pub peg_radius_m: f64,
}

impl Plate {
    /// Every figure finite, sizes positive.
    pub fn validate(&self) -> Result<(), VizError> {
        let sizes = [
            ("thickness_m", self.thickness_m),
            ("half_size_m", self.half_size_m),
            ("hole_radius_m", self.hole_radius_m),
            ("hole_depth_m", self.hole_depth_m),
            ("peg_radius_m", self.peg_radius_m),
        ];
        for (name, v) in sizes {
            if !(v.is_finite() && v > 0.0) {
                return Err(VizError::Plate(format!(
                    "{name} = {v} must be finite and positive"
                )));
            }
        }
        let points = std::iter::once(&self.top_centre_m).chain(&self.hole_centres_m);
        if points.flat_map(|p| p.iter()).any(|v| !v.is_finite()) {
            return Err(VizError::Plate("a position is not finite".into()));
        }
        Ok(())
    }
}
