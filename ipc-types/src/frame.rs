//! `UsFrame` (an ultrasound image with the robot state at capture) and `CanWireFrame` (one CAN
//! frame on the shared-memory bus).

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::validate::{code, finite, in_range};
use crate::{Header, Message, RobotState, ValidationError, wire_enum};

/// Largest width or height of a frame.
pub const FRAME_MAX_SIDE: u32 = 1024;
/// Pixel capacity of a [`UsFrame`]: 1024 x 1024 u8.
pub const FRAME_PIXEL_CAPACITY: usize = (FRAME_MAX_SIDE * FRAME_MAX_SIDE) as usize;
/// How far from a frame's capture its embedded [`crate::RobotState`] may be stamped: a frame
/// with no state that close (a silent controller) carries a zeroed one (not settled) instead of
/// an old pose and `settled` flag.
pub const FRAME_STATE_MAX_GAP_NS: u64 = 25_000_000;

wire_enum! {
    /// Where a frame came from.
    pub enum FrameSource {
        /// The simulated rig (`sono-hil world`).
        Hil = 0,
        /// A V4L2 video grabber on the ultrasound machine's video output.
        V4l2 = 1,
        /// A replay of recorded frames.
        Replay = 2,
    }
}

/// One grey-level ultrasound image, row-major, `width * height` valid bytes at the start of
/// `pixels`. About 1 MiB: always loan it and write it in place, never build it on the stack.
#[derive(Debug, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::UsFrame")]
pub struct UsFrame {
    /// Version, frame sequence number, capture stamp.
    pub header: Header,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels (depth direction).
    pub height: u32,
    /// [`FrameSource`] code.
    pub source: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Physical size of a pixel: lateral, axial.
    pub pixel_spacing_m: [f64; 2],
    /// Receive gain the frame was acquired with.
    pub gain_db: f64,
    /// The controller's state sample nearest to the capture stamp.
    pub state: RobotState,
    /// Pixels; only the first `width * height` are meaningful.
    pub pixels: [u8; FRAME_PIXEL_CAPACITY],
}

impl Message for UsFrame {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl UsFrame {
    /// Checks version, size, spacing, gain and the embedded state.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        self.pixel_count()?;
        code::<FrameSource>("source", self.source)?;
        Self::validate_optics(self.pixel_spacing_m, self.gain_db)?;
        self.state.validate()
    }

    /// Checks a pixel spacing (each 1 um..1 cm) and a gain (finite) as [`UsFrame::validate`]
    /// does: for sources that carry their own (a recording's lines).
    pub fn validate_optics(pixel_spacing_m: [f64; 2], gain_db: f64) -> Result<(), ValidationError> {
        in_range("pixel_spacing_m[0]", pixel_spacing_m[0], 1e-6, 1e-2)?;
        in_range("pixel_spacing_m[1]", pixel_spacing_m[1], 1e-6, 1e-2)?;
        finite("gain_db", gain_db).map(|_| ())
    }

    /// `width * height` when the size is possible.
    pub fn pixel_count(&self) -> Result<usize, ValidationError> {
        let (width, height) = (self.width, self.height);
        let side_ok = |side: u32| (1..=FRAME_MAX_SIDE).contains(&side);
        if side_ok(width) && side_ok(height) {
            Ok(width as usize * height as usize)
        } else {
            Err(ValidationError::ImpossibleFrameSize {
                width,
                height,
                max_side: FRAME_MAX_SIDE,
                capacity: FRAME_PIXEL_CAPACITY,
            })
        }
    }

    /// The valid pixels, row-major; `None` when the size is impossible.
    pub fn image(&self) -> Option<&[u8]> {
        self.pixel_count().ok().map(|n| &self.pixels[..n])
    }
}

/// Buses one shared-memory CAN service carries (a bus plan's `[arm] interfaces`, at most).
pub const CAN_BUSES: usize = 4;

/// One classic CAN frame on the shared-memory bus.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::CanWireFrame")]
pub struct CanWireFrame {
    /// Version, the sender's sequence number on this frame's bus, send stamp.
    pub header: Header,
    /// Identifier of the sending bus endpoint, so an endpoint can skip its own frames like a
    /// CAN controller does.
    pub sender_id: u64,
    /// 11-bit CAN identifier.
    pub can_id: u32,
    /// Data length 0..=8.
    pub dlc: u8,
    /// The bus of the plan the frame is on, `0..CAN_BUSES`.
    pub bus: u8,
    /// Reserved, zero.
    pub reserved: [u8; 2],
    /// Data bytes; only the first `dlc` are meaningful.
    pub data: [u8; 8],
}

impl Message for CanWireFrame {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl CanWireFrame {
    /// Checks version, the 11-bit identifier and the length.
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        if self.can_id > 0x7FF {
            return Err(ValidationError::OutOfRange {
                field: "can_id",
                value: self.can_id as f64,
                min: 0.0,
                max: 2047.0,
            });
        }
        if self.dlc > 8 {
            return Err(ValidationError::OutOfRange {
                field: "dlc",
                value: self.dlc as f64,
                min: 0.0,
                max: 8.0,
            });
        }
        if usize::from(self.bus) >= CAN_BUSES {
            return Err(ValidationError::OutOfRange {
                field: "bus",
                value: f64::from(self.bus),
                min: 0.0,
                max: (CAN_BUSES - 1) as f64,
            });
        }
        Ok(())
    }
}

/// Frames one endpoint of the shared-memory bus sends in one sample at most.
pub const CAN_BATCH_FRAMES: usize = 32;

/// The frames one endpoint of the shared-memory bus sent in one cycle (or at once), on every bus
/// of the plan, in send order: one shared-memory sample instead of one per frame. Each frame keeps its own header
/// (its sender's per-frame sequence number, its send stamp), so a receiver judges loss and
/// timing per frame whatever the batching.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sono::CanWireBatch")]
pub struct CanWireBatch {
    /// Version, the sender's batch number, publish stamp.
    pub header: Header,
    /// Frames in use (the first `len` of `frames`).
    pub len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The frames; only the first `len` are meaningful.
    pub frames: [CanWireFrame; CAN_BATCH_FRAMES],
}

impl Message for CanWireBatch {
    fn header(&self) -> &Header {
        &self.header
    }
}

impl CanWireBatch {
    /// An empty batch stamped `header`.
    pub const fn new(header: Header) -> Self {
        const EMPTY: CanWireFrame = CanWireFrame {
            header: Header::new(0, 0),
            sender_id: 0,
            can_id: 0,
            dlc: 0,
            bus: 0,
            reserved: [0; 2],
            data: [0; 8],
        };
        Self {
            header,
            len: 0,
            reserved: 0,
            frames: [EMPTY; CAN_BATCH_FRAMES],
        }
    }

    /// The frames in use, or `None` when `len` is beyond the capacity (each frame is checked
    /// on its own with [`CanWireFrame::validate`]).
    pub fn frames(&self) -> Option<&[CanWireFrame]> {
        self.frames.get(..usize::try_from(self.len).ok()?)
    }
}
