//! CiA 402 drive state machine: statusword decoding and controlword generation (master side),
//! and the drive's own state machine (device side, for the fake arm).
//!
//! Master side: [`DriveState::from_statusword`] decodes bits 0-3, 5 and 6 of the statusword;
//! [`next_controlword`] is a pure function of the decoded state, the [`Goal`] and the
//! controlword sent last tick, so that fault reset can produce the rising edge of bit 7 by
//! alternating 0x0000 / 0x0080. [`DriveMaster`] wraps that for one drive; its
//! [`DriveMaster::enabled`] hands out an [`Enabled`] proof, the only way to build a CSP
//! set-point with "enable operation" in it (typestate where it pays: a target position can reach
//! the drive only while the drive said it is in Operation enabled).
//!
//! Device side: [`DeviceDrive`] applies controlword commands per the CiA 402 transition table
//! (transitions 2-12 and 15), plus local events: faults (13, 14) and a locally triggered quick
//! stop (the reaction to 0x6007 = 3 when the connection is lost).

use crate::pdo::Rpdo1;

/// Controlword commands (bits 0-3 and 7; CSP-mode bits 4-6 and halt bit 8 stay 0).
pub mod controlword {
    /// Disable voltage: to Switch on disabled.
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop (bit 2 low, bit 1 high).
    pub const QUICK_STOP: u16 = 0x0002;
    /// Shutdown: to Ready to switch on.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on (also "disable operation" from Operation enabled).
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation.
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Fault reset, acting on the rising edge.
    pub const FAULT_RESET: u16 = 0x0080;
}

/// Statusword bits beyond the state pattern.
pub mod statusword {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 5: quick stop (0 = quick stop active).
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (controlword is processed).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 10: target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Bit 11: internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// Bit 12 in CSP: drive follows the command value.
    pub const FOLLOWS_COMMAND: u16 = 1 << 12;
    /// Bit 13 in CSP: following error.
    pub const FOLLOWING_ERROR: u16 = 1 << 13;
}

/// The eight states of the CiA 402 power drive state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DriveState {
    /// Initialising; the drive moves on by itself.
    NotReadyToSwitchOn,
    /// Initialised, power stage off; accepts Shutdown.
    SwitchOnDisabled,
    /// Power stage may be energised; accepts Switch on.
    ReadyToSwitchOn,
    /// Power stage on, no torque; accepts Enable operation.
    SwitchedOn,
    /// Following set-points.
    OperationEnabled,
    /// Stopping (or stopped) on the quick-stop ramp.
    QuickStopActive,
    /// Reacting to a fault (braking); the drive moves to Fault by itself.
    FaultReactionActive,
    /// Faulted, power stage off; leaves only on a fault-reset edge.
    Fault,
}

/// The statusword matches none of the eight state patterns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("statusword {statusword:#06x} matches no CiA 402 state")]
pub struct UnknownStatusword {
    /// The statusword.
    pub statusword: u16,
}

impl DriveState {
    /// Decodes the state from a statusword (masks 0x4F / 0x6F). RT-safe.
    pub const fn from_statusword(sw: u16) -> Result<Self, UnknownStatusword> {
        match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => Ok(DriveState::NotReadyToSwitchOn),
            (0x40, _) => Ok(DriveState::SwitchOnDisabled),
            (_, 0x21) => Ok(DriveState::ReadyToSwitchOn),
            (_, 0x23) => Ok(DriveState::SwitchedOn),
            (_, 0x27) => Ok(DriveState::OperationEnabled),
            (_, 0x07) => Ok(DriveState::QuickStopActive),
            (0x0F, _) => Ok(DriveState::FaultReactionActive),
            (0x08, _) => Ok(DriveState::Fault),
            _ => Err(UnknownStatusword { statusword: sw }),
        }
    }

    /// The state pattern a drive reports (bits 0-3, 5, 6; bit 4 "voltage enabled" added for the
    /// states with the power stage on).
    pub const fn statusword_bits(self) -> u16 {
        match self {
            DriveState::NotReadyToSwitchOn => 0x0000,
            DriveState::SwitchOnDisabled => 0x0040,
            DriveState::ReadyToSwitchOn => 0x0021 | statusword::VOLTAGE_ENABLED,
            DriveState::SwitchedOn => 0x0023 | statusword::VOLTAGE_ENABLED,
            DriveState::OperationEnabled => 0x0027 | statusword::VOLTAGE_ENABLED,
            DriveState::QuickStopActive => 0x0007 | statusword::VOLTAGE_ENABLED,
            DriveState::FaultReactionActive => 0x000F,
            DriveState::Fault => 0x0008,
        }
    }

    /// Whether the drive is in one of the two fault states.
    pub const fn is_fault(self) -> bool {
        matches!(self, DriveState::Fault | DriveState::FaultReactionActive)
    }
}

/// What the master wants the drive to be doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Goal {
    /// Operation enabled, following set-points.
    Enabled,
    /// Power stage off (Switch on disabled), via a controlled "disable operation" when enabled.
    Disabled,
    /// Quick stop now; the drive ends in Quick stop active or Switch on disabled.
    QuickStop,
    /// Clear a fault; ends in Switch on disabled. A fault is never cleared by `Enabled` alone:
    /// the controller latches faults until an explicit reset.
    FaultReset,
}

/// The controlword that moves a drive in `state` one step toward `goal`. `last` is the
/// controlword sent on the previous tick (for the fault-reset edge). Pure and RT-safe.
///
/// | state \ goal | Enabled | Disabled | QuickStop | FaultReset |
/// |---|---|---|---|---|
/// | Not ready to switch on | 0x0000 | 0x0000 | 0x0002 | 0x0000 |
/// | Switch on disabled | 0x0006 | 0x0000 | 0x0002 | 0x0000 |
/// | Ready to switch on | 0x0007 | 0x0000 | 0x0002 | 0x0000 |
/// | Switched on | 0x000F | 0x0000 | 0x0002 | 0x0000 |
/// | Operation enabled | 0x000F | 0x0007 | 0x0002 | 0x0000 |
/// | Quick stop active | 0x0000 | 0x0000 | 0x0002 | 0x0000 |
/// | Fault reaction active | 0x0000 | 0x0000 | 0x0000 | 0x0000 |
/// | Fault | 0x0000 | 0x0000 | 0x0000 | 0x0080 if `last` was not, else 0x0000 |
///
/// From Quick stop active the way back to Enabled goes through Switch on disabled (transition
/// 12), so that re-enabling is always the same deliberate sequence. FaultReset in a non-fault
/// state sends 0x0000, which disables a running drive: ask for FaultReset only when faulted.
pub const fn next_controlword(state: DriveState, goal: Goal, last: u16) -> u16 {
    use controlword::*;
    match (state, goal) {
        (DriveState::Fault, Goal::FaultReset) => {
            if last & FAULT_RESET != 0 {
                DISABLE_VOLTAGE
            } else {
                FAULT_RESET
            }
        }
        (DriveState::Fault | DriveState::FaultReactionActive, _) => DISABLE_VOLTAGE,
        (_, Goal::QuickStop) => QUICK_STOP,
        (_, Goal::FaultReset) => DISABLE_VOLTAGE,
        (DriveState::OperationEnabled, Goal::Disabled) => SWITCH_ON,
        (_, Goal::Disabled) => DISABLE_VOLTAGE,
        (DriveState::SwitchOnDisabled, Goal::Enabled) => SHUTDOWN,
        (DriveState::ReadyToSwitchOn, Goal::Enabled) => SWITCH_ON,
        (DriveState::SwitchedOn | DriveState::OperationEnabled, Goal::Enabled) => ENABLE_OPERATION,
        (DriveState::NotReadyToSwitchOn | DriveState::QuickStopActive, Goal::Enabled) => {
            DISABLE_VOLTAGE
        }
    }
}

/// Whether `state` is where `goal` ends.
pub const fn goal_reached(state: DriveState, goal: Goal) -> bool {
    match goal {
        Goal::Enabled => matches!(state, DriveState::OperationEnabled),
        Goal::Disabled | Goal::FaultReset => matches!(state, DriveState::SwitchOnDisabled),
        Goal::QuickStop => matches!(
            state,
            DriveState::QuickStopActive | DriveState::SwitchOnDisabled
        ),
    }
}

/// Proof that the last statusword of a drive said Operation enabled; only [`DriveMaster::enabled`]
/// makes one. It builds the CSP set-point.
#[derive(Debug)]
pub struct Enabled<'a> {
    master: &'a mut DriveMaster,
}

impl Enabled<'_> {
    /// RPDO1 with "enable operation" and the target position (counts). RT-safe.
    pub fn command(self, target_position: i32) -> Rpdo1 {
        self.master.last = controlword::ENABLE_OPERATION;
        Rpdo1 {
            controlword: controlword::ENABLE_OPERATION,
            target_position,
        }
    }
}

/// Master-side CiA 402 handling of one drive: the goal, the last state and the last controlword.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveMaster {
    goal: Goal,
    state: Option<DriveState>,
    last: u16,
}

impl Default for DriveMaster {
    fn default() -> Self {
        Self::new()
    }
}

impl DriveMaster {
    /// A master that wants the drive disabled and has not heard from it yet.
    pub const fn new() -> Self {
        Self {
            goal: Goal::Disabled,
            state: None,
            last: controlword::DISABLE_VOLTAGE,
        }
    }

    /// Sets what the drive should be doing. RT-safe.
    pub fn set_goal(&mut self, goal: Goal) {
        self.goal = goal;
    }

    /// The current goal.
    pub const fn goal(&self) -> Goal {
        self.goal
    }

    /// The state from the last valid statusword, if any.
    pub const fn state(&self) -> Option<DriveState> {
        self.state
    }

    /// Takes in a statusword (from TPDO1). An unknown pattern leaves the state as it was and is
    /// returned as an error. RT-safe.
    pub fn on_statusword(&mut self, sw: u16) -> Result<DriveState, UnknownStatusword> {
        let s = DriveState::from_statusword(sw)?;
        self.state = Some(s);
        Ok(s)
    }

    /// Whether the drive is where the goal ends.
    pub fn goal_reached(&self) -> bool {
        self.state.is_some_and(|s| goal_reached(s, self.goal))
    }

    /// The controlword for this tick; remembers it for the fault-reset edge. Before any
    /// statusword it sends 0x0000. RT-safe.
    pub fn next_controlword(&mut self) -> u16 {
        let cw = match self.state {
            Some(s) => next_controlword(s, self.goal, self.last),
            None => controlword::DISABLE_VOLTAGE,
        };
        self.last = cw;
        cw
    }

    /// The proof needed to send a set-point, when the goal is Enabled and the drive is in
    /// Operation enabled. RT-safe.
    pub fn enabled(&mut self) -> Option<Enabled<'_>> {
        (self.goal == Goal::Enabled && self.state == Some(DriveState::OperationEnabled))
            .then_some(Enabled { master: self })
    }

    /// RPDO1 for this tick: the set-point when [`enabled`](Self::enabled), otherwise the next
    /// state-machine controlword with `hold_position` (pass the actual position, so that the
    /// drive does not jump when it enables). RT-safe.
    pub fn command(&mut self, target_position: i32, hold_position: i32) -> Rpdo1 {
        if let Some(e) = self.enabled() {
            return e.command(target_position);
        }
        Rpdo1 {
            controlword: self.next_controlword(),
            target_position: hold_position,
        }
    }
}

/// The controlword commands a drive distinguishes (CiA 402 "device control commands").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// xxxx x110 (bit 7 low).
    Shutdown,
    /// xxxx 0111.
    SwitchOn,
    /// xxxx 1111.
    EnableOperation,
    /// xxxx xx0x.
    DisableVoltage,
    /// xxxx x01x.
    QuickStop,
    /// Bit 7 high: fault reset (acts on the rising edge).
    FaultReset,
}

impl Command {
    /// Decodes the command bits of a controlword. RT-safe.
    pub const fn from_controlword(cw: u16) -> Self {
        if cw & 0x0080 != 0 {
            Command::FaultReset
        } else if cw & 0x0002 == 0 {
            Command::DisableVoltage
        } else if cw & 0x0004 == 0 {
            Command::QuickStop
        } else if cw & 0x0001 == 0 {
            Command::Shutdown
        } else if cw & 0x0008 == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// What a drive does at the end of a quick stop (object 0x605A, quick stop option code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum QuickStopOption {
    /// Codes 1-4: after stopping, go to Switch on disabled (default code 2).
    ThenSwitchOnDisabled,
    /// Codes 5-8: stay in Quick stop active; Enable operation resumes (transition 16).
    StayInQuickStop,
}

/// Device-side CiA 402 state machine (the fake drive).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceDrive {
    state: DriveState,
    last_cw: u16,
    quick_stop_option: QuickStopOption,
    flags: u16,
}

impl DeviceDrive {
    /// A drive that finished initialising (automatic transitions 0 and 1): Switch on disabled.
    pub const fn new(quick_stop_option: QuickStopOption) -> Self {
        Self {
            state: DriveState::SwitchOnDisabled,
            last_cw: 0,
            quick_stop_option,
            flags: statusword::REMOTE,
        }
    }

    /// The current state.
    pub const fn state(&self) -> DriveState {
        self.state
    }

    /// What the drive does at the end of a quick stop from now on (object 0x605A written).
    pub fn set_quick_stop_option(&mut self, option: QuickStopOption) {
        self.quick_stop_option = option;
    }

    /// The statusword: the state pattern plus the flags set with [`set_flags`](Self::set_flags)
    /// (bit 9 "remote" by default). RT-safe.
    pub const fn statusword(&self) -> u16 {
        self.state.statusword_bits() | self.flags
    }

    /// Sets the extra statusword bits (warning, target reached, following error, remote...);
    /// the state bits 0-6 are ignored.
    pub fn set_flags(&mut self, flags: u16) {
        self.flags = flags & !0x007F;
    }

    /// Whether the drive produces torque and follows (or ramps down from) set-points.
    pub const fn power_enabled(&self) -> bool {
        matches!(
            self.state,
            DriveState::OperationEnabled
                | DriveState::QuickStopActive
                | DriveState::FaultReactionActive
        )
    }

    /// Applies a received controlword and returns the new state. RT-safe.
    pub fn on_controlword(&mut self, cw: u16) -> DriveState {
        use DriveState as S;
        let rising_reset = cw & 0x0080 != 0 && self.last_cw & 0x0080 == 0;
        self.last_cw = cw;
        let cmd = Command::from_controlword(cw);
        self.state = match (self.state, cmd) {
            (S::Fault, Command::FaultReset) if rising_reset => S::SwitchOnDisabled, // 15
            (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, _) => self.state,
            (_, Command::FaultReset) => self.state,
            (S::SwitchOnDisabled, Command::Shutdown) => S::ReadyToSwitchOn, // 2
            (S::ReadyToSwitchOn, Command::SwitchOn) => S::SwitchedOn,       // 3
            (S::ReadyToSwitchOn, Command::EnableOperation) => S::OperationEnabled, // 3 + 4
            (S::SwitchedOn, Command::EnableOperation) => S::OperationEnabled, // 4
            (S::OperationEnabled, Command::SwitchOn) => S::SwitchedOn,      // 5
            (S::SwitchedOn | S::OperationEnabled, Command::Shutdown) => S::ReadyToSwitchOn, // 6, 8
            (S::ReadyToSwitchOn | S::SwitchedOn, Command::DisableVoltage | Command::QuickStop) => {
                S::SwitchOnDisabled
            } // 7, 10
            (S::OperationEnabled, Command::DisableVoltage) => S::SwitchOnDisabled, // 9
            (S::OperationEnabled, Command::QuickStop) => S::QuickStopActive, // 11
            (S::QuickStopActive, Command::DisableVoltage) => S::SwitchOnDisabled, // 12
            (S::QuickStopActive, Command::EnableOperation)
                if self.quick_stop_option == QuickStopOption::StayInQuickStop =>
            {
                S::OperationEnabled // 16
            }
            (s, _) => s,
        };
        self.state
    }

    /// A locally detected quick stop (e.g. connection lost with 0x6007 = 3): from Operation
    /// enabled to Quick stop active (transition 11); other states are left alone.
    pub fn quick_stop(&mut self) {
        if self.state == DriveState::OperationEnabled {
            self.state = DriveState::QuickStopActive;
        }
    }

    /// The quick-stop ramp has ended: to Switch on disabled if the option code says so.
    pub fn quick_stop_complete(&mut self) {
        if self.state == DriveState::QuickStopActive
            && self.quick_stop_option == QuickStopOption::ThenSwitchOnDisabled
        {
            self.state = DriveState::SwitchOnDisabled;
        }
    }

    /// A fault occurred: to Fault reaction active (transition 13) unless already faulted.
    pub fn fault(&mut self) {
        if !self.state.is_fault() {
            self.state = DriveState::FaultReactionActive;
        }
    }

    /// The fault reaction has ended: to Fault (transition 14).
    pub fn fault_reaction_complete(&mut self) {
        if self.state == DriveState::FaultReactionActive {
            self.state = DriveState::Fault;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [DriveState; 8] = [
        DriveState::NotReadyToSwitchOn,
        DriveState::SwitchOnDisabled,
        DriveState::ReadyToSwitchOn,
        DriveState::SwitchedOn,
        DriveState::OperationEnabled,
        DriveState::QuickStopActive,
        DriveState::FaultReactionActive,
        DriveState::Fault,
    ];

    #[test]
    fn every_state_pattern_decodes_to_its_state() {
        for s in ALL {
            assert_eq!(DriveState::from_statusword(s.statusword_bits()), Ok(s));
            // Upper bits (remote, target reached, warning) do not change the state.
            assert_eq!(
                DriveState::from_statusword(s.statusword_bits() | 0xFE80),
                Ok(s)
            );
        }
    }

    #[test]
    fn textbook_statuswords_decode() {
        assert_eq!(
            DriveState::from_statusword(0x0250),
            Ok(DriveState::SwitchOnDisabled)
        );
        assert_eq!(
            DriveState::from_statusword(0x0231),
            Ok(DriveState::ReadyToSwitchOn)
        );
        assert_eq!(
            DriveState::from_statusword(0x0233),
            Ok(DriveState::SwitchedOn)
        );
        assert_eq!(
            DriveState::from_statusword(0x0237),
            Ok(DriveState::OperationEnabled)
        );
        assert_eq!(
            DriveState::from_statusword(0x0217),
            Ok(DriveState::QuickStopActive)
        );
        assert_eq!(DriveState::from_statusword(0x0218), Ok(DriveState::Fault));
        assert_eq!(
            DriveState::from_statusword(0x0001),
            Err(UnknownStatusword { statusword: 1 })
        );
    }

    #[test]
    fn fault_reset_alternates_between_0000_and_0080() {
        let mut last = 0;
        let mut seen = [0u16; 4];
        for s in &mut seen {
            last = next_controlword(DriveState::Fault, Goal::FaultReset, last);
            *s = last;
        }
        assert_eq!(seen, [0x0080, 0x0000, 0x0080, 0x0000]);
    }

    #[test]
    fn enabled_goal_never_resets_a_fault() {
        for last in [0, 0x80, 0x0F] {
            assert_eq!(next_controlword(DriveState::Fault, Goal::Enabled, last), 0);
        }
    }

    #[test]
    fn controlword_commands_decode_per_the_cia402_table() {
        assert_eq!(Command::from_controlword(0x0006), Command::Shutdown);
        assert_eq!(Command::from_controlword(0x0007), Command::SwitchOn);
        assert_eq!(Command::from_controlword(0x000F), Command::EnableOperation);
        assert_eq!(Command::from_controlword(0x0000), Command::DisableVoltage);
        assert_eq!(Command::from_controlword(0x000D), Command::DisableVoltage);
        assert_eq!(Command::from_controlword(0x0002), Command::QuickStop);
        assert_eq!(Command::from_controlword(0x000B), Command::QuickStop);
        assert_eq!(Command::from_controlword(0x0080), Command::FaultReset);
    }

    #[test]
    fn a_held_fault_reset_bit_resets_only_once() {
        let mut d = DeviceDrive::new(QuickStopOption::ThenSwitchOnDisabled);
        d.fault();
        d.fault_reaction_complete();
        d.on_controlword(0x0080);
        assert_eq!(d.state(), DriveState::SwitchOnDisabled);
        d.fault();
        d.fault_reaction_complete();
        d.on_controlword(0x0080); // still high: no edge
        assert_eq!(d.state(), DriveState::Fault);
    }

    #[test]
    fn device_statusword_shows_quick_stop_bit_low_only_in_quick_stop() {
        let mut d = DeviceDrive::new(QuickStopOption::StayInQuickStop);
        for cw in [0x06, 0x07, 0x0F] {
            d.on_controlword(cw);
        }
        assert_eq!(d.statusword(), 0x0237);
        d.on_controlword(0x02);
        assert_eq!(d.statusword(), 0x0217);
        d.on_controlword(0x0F);
        assert_eq!(d.state(), DriveState::OperationEnabled);
    }
}
