//! Haptics: a user's stylus drives a tool and feels the contact force at 1 kHz.
//!
//! [`HapticDevice`] abstracts the hardware (SI units); [`ScriptedDevice`] replays a
//! trajectory, [`OpenHapticsDevice`] drives a PHANToM / Geomagic Touch through the
//! OpenHaptics HD library loaded at run time, [`ForceDimensionDevice`] an omega, sigma,
//! delta, lambda or Falcon through Force Dimension's libdhd (also loaded at run time),
//! [`HaplyDevice`] an Inverse3 through the Haply Inverse Service's WebSocket API. [`run_session`] runs the servo loop
//! ([`servo`]) against the physics on its own thread.

pub mod clock;
pub mod coupling;
pub mod device;
pub mod forcedimension;
pub mod haply;
pub mod mapping;
pub mod mouse;
pub mod openhaptics;
pub mod scripted;
pub mod servo;
pub mod session;

pub use clock::{Clock, RealClock, SimClock};
pub use coupling::CouplingParams;
pub use device::{DeviceSpecs, DeviceState, HapticDevice, Wrench};
pub use forcedimension::ForceDimensionDevice;
pub use haply::HaplyDevice;
pub use mouse::{MouseDevice, MouseHandle};
pub use openhaptics::OpenHapticsDevice;
pub use scripted::ScriptedDevice;
pub use servo::{DeviceMap, LoopStats, ServoSettings, TickRecord};
pub use session::{
    HapticSetup, SessionControl, SessionReport, run_session, run_session_simulated,
    run_session_with,
};
