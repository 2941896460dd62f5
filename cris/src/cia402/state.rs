//! The CiA 402 power drive state machine as code tables: controlword bits and commands, the
//! object indices used here, the states and their statusword bits, the device side of the
//! machine and the master's enable sequence. Pure; nothing here depends on a driver.

use std::fmt;

/// Controlword bit 0: switch on.
pub const CW_SWITCH_ON: u16 = 0x0001;
/// Controlword bit 1: enable voltage.
pub const CW_ENABLE_VOLTAGE: u16 = 0x0002;
/// Controlword bit 2: quick stop (active low: 0 requests a quick stop).
pub const CW_QUICK_STOP: u16 = 0x0004;
/// Controlword bit 3: enable operation.
pub const CW_ENABLE_OPERATION: u16 = 0x0008;
/// Controlword bit 7: fault reset (on the rising edge).
pub const CW_FAULT_RESET: u16 = 0x0080;
/// Controlword bit 8: halt.
pub const CW_HALT: u16 = 0x0100;

/// The controlword commands (CiA 402 Table 5).
pub mod command {
    /// Shutdown (transitions 2, 6, 8): `0b0000_0110`.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on (3) and Disable operation (5): `0b0000_0111`.
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation (4, 16), also Switch on + enable operation (3 + 4): `0b0000_1111`.
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage (7, 9, 10, 12): `0b0000_0000`.
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop (7, 10, 11): `0b0000_0010`.
    pub const QUICK_STOP: u16 = 0x0002;
    /// Fault reset (15), on the rising edge of bit 7: `0b1000_0000`.
    pub const FAULT_RESET: u16 = 0x0080;
}

/// Statusword bit 4: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 0x0010;
/// Statusword bit 7: warning.
pub const SW_WARNING: u16 = 0x0080;
/// Statusword bit 9: remote (the drive follows the controlword).
pub const SW_REMOTE: u16 = 0x0200;
/// Statusword bit 10: target reached.
pub const SW_TARGET_REACHED: u16 = 0x0400;

/// The object indices of the drive profile used here.
pub mod object {
    /// Controlword (u16).
    pub const CONTROLWORD: u16 = 0x6040;
    /// Statusword (u16).
    pub const STATUSWORD: u16 = 0x6041;
    /// Quick stop option code (i16).
    pub const QUICK_STOP_OPTION: u16 = 0x605A;
    /// Modes of operation (i8): 3 is profile velocity.
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    /// Modes of operation display (i8).
    pub const MODES_DISPLAY: u16 = 0x6061;
    /// Position actual value (i32, increments).
    pub const POSITION_ACTUAL: u16 = 0x6064;
    /// Velocity actual value (i32, increments/s).
    pub const VELOCITY_ACTUAL: u16 = 0x606C;
    /// Target velocity (i32, increments/s).
    pub const TARGET_VELOCITY: u16 = 0x60FF;
    /// Error code (u16): the last EMCY code.
    pub const ERROR_CODE: u16 = 0x603F;
    /// Abort connection option code (i16): what the drive does when it loses its master
    /// (0 nothing, 1 fault, 2 disable voltage, 3 quick stop).
    pub const ABORT_CONNECTION_OPTION: u16 = 0x6007;
}

/// The name of an object the base uses (CiA 301 communication objects and CiA 402), for
/// messages; `object` for any other.
pub fn object_name(index: u16) -> &'static str {
    match index {
        0x1000 => "device type",
        0x1008 => "device name",
        0x1016 => "consumer heartbeat time",
        0x1017 => "producer heartbeat time",
        0x1400..=0x15FF => "RPDO communication parameter",
        0x1600..=0x17FF => "RPDO mapping",
        0x1800..=0x19FF => "TPDO communication parameter",
        0x1A00..=0x1BFF => "TPDO mapping",
        object::ERROR_CODE => "error code",
        object::ABORT_CONNECTION_OPTION => "abort connection option code",
        object::CONTROLWORD => "controlword",
        object::STATUSWORD => "statusword",
        object::QUICK_STOP_OPTION => "quick stop option code",
        object::MODES_OF_OPERATION => "modes of operation",
        object::MODES_DISPLAY => "modes of operation display",
        object::POSITION_ACTUAL => "position actual value",
        object::VELOCITY_ACTUAL => "velocity actual value",
        object::TARGET_VELOCITY => "target velocity",
        _ => "object",
    }
}

/// Mode of operation 3: profile velocity.
pub const MODE_PROFILE_VELOCITY: i8 = 3;

/// A state of the CiA 402 power drive state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum State {
    /// Initialising (`xxxx xxxx x0xx 0000`).
    NotReadyToSwitchOn,
    /// Power stage off, waiting for Shutdown (`x1xx 0000`).
    SwitchOnDisabled,
    /// Ready (`x01x 0001`).
    ReadyToSwitchOn,
    /// Power stage on, no torque (`x01x 0011`).
    SwitchedOn,
    /// The drive follows its set-point (`x01x 0111`).
    OperationEnabled,
    /// Stopping on the quick stop ramp (`x00x 0111`).
    QuickStopActive,
    /// Reacting to a fault (`x0xx 1111`).
    FaultReactionActive,
    /// Faulted (`x0xx 1000`).
    Fault,
}

impl State {
    /// The state a statusword reports, or `None` for a bit pattern the profile does not define.
    pub fn from_statusword(sw: u16) -> Option<State> {
        Some(match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => State::NotReadyToSwitchOn,
            (0x40, _) => State::SwitchOnDisabled,
            (0x0F, _) => State::FaultReactionActive,
            (0x08, _) => State::Fault,
            (_, 0x21) => State::ReadyToSwitchOn,
            (_, 0x23) => State::SwitchedOn,
            (_, 0x27) => State::OperationEnabled,
            (_, 0x07) => State::QuickStopActive,
            _ => return None,
        })
    }

    /// The statusword bits of this state (bits 0–6: a drive ORs in remote, target reached...).
    pub fn statusword_bits(self) -> u16 {
        match self {
            State::NotReadyToSwitchOn => 0x0000,
            State::SwitchOnDisabled => 0x0040,
            State::ReadyToSwitchOn => 0x0021,
            State::SwitchedOn => 0x0023 | SW_VOLTAGE_ENABLED,
            State::OperationEnabled => 0x0027 | SW_VOLTAGE_ENABLED,
            State::QuickStopActive => 0x0007 | SW_VOLTAGE_ENABLED,
            State::FaultReactionActive => 0x000F,
            State::Fault => 0x0008,
        }
    }

    /// Whether the drive follows its set-point.
    pub fn is_enabled(self) -> bool {
        self == State::OperationEnabled
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            State::NotReadyToSwitchOn => "Not ready to switch on",
            State::SwitchOnDisabled => "Switch on disabled",
            State::ReadyToSwitchOn => "Ready to switch on",
            State::SwitchedOn => "Switched on",
            State::OperationEnabled => "Operation enabled",
            State::QuickStopActive => "Quick stop active",
            State::FaultReactionActive => "Fault reaction active",
            State::Fault => "Fault",
        })
    }
}

/// Displays a statusword with the state it reports: `0x0637 (Operation enabled)`.
#[derive(Clone, Copy, Debug)]
pub struct Statusword(pub u16);

impl fmt::Display for Statusword {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match State::from_statusword(self.0) {
            Some(s) => write!(f, "0x{:04X} ({s})", self.0),
            None => write!(f, "0x{:04X} (undefined state)", self.0),
        }
    }
}

/// A command decoded from a controlword by a drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Command {
    /// `0xxx x110`.
    Shutdown,
    /// `0xx0 0111`: Switch on, or Disable operation in Operation enabled.
    SwitchOn,
    /// `0xx0 1111`: Enable operation (from Ready to switch on: Switch on + Enable operation).
    EnableOperation,
    /// `0xxx xx0x`.
    DisableVoltage,
    /// `0xxx x01x`.
    QuickStop,
    /// Bit 7 rose.
    FaultReset,
}

impl Command {
    /// Decodes `cw`, given the previous controlword (for the fault reset edge).
    pub fn from_controlword(cw: u16, previous: u16) -> Command {
        if cw & CW_FAULT_RESET != 0 && previous & CW_FAULT_RESET == 0 {
            return Command::FaultReset;
        }
        if cw & CW_ENABLE_VOLTAGE == 0 {
            Command::DisableVoltage
        } else if cw & CW_QUICK_STOP == 0 {
            Command::QuickStop
        } else if cw & CW_SWITCH_ON == 0 {
            Command::Shutdown
        } else if cw & CW_ENABLE_OPERATION == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// The device side of the state machine: what a drive does with a controlword. The drive
/// simulator uses it; the python test peer implements the same table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DeviceStateMachine {
    state: State,
    last_controlword: u16,
}

impl Default for DeviceStateMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl DeviceStateMachine {
    /// A drive that has just powered up (Not ready to switch on).
    pub fn new() -> Self {
        DeviceStateMachine {
            state: State::NotReadyToSwitchOn,
            last_controlword: 0,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Transitions 0 and 1: the self-test passed; Switch on disabled.
    pub fn boot(&mut self) {
        if self.state == State::NotReadyToSwitchOn {
            self.state = State::SwitchOnDisabled;
        }
    }

    /// Applies a controlword; returns the transition number taken (CiA 402 numbering; `34`
    /// for the combined 3 + 4), or `None` if the command does nothing in this state.
    pub fn on_controlword(&mut self, cw: u16) -> Option<u8> {
        let cmd = Command::from_controlword(cw, self.last_controlword);
        self.last_controlword = cw;
        use State as S;
        let (next, transition) = match (self.state, cmd) {
            (S::SwitchOnDisabled, Command::Shutdown) => (S::ReadyToSwitchOn, 2),
            (S::ReadyToSwitchOn, Command::SwitchOn) => (S::SwitchedOn, 3),
            (S::ReadyToSwitchOn, Command::EnableOperation) => (S::OperationEnabled, 34),
            (S::ReadyToSwitchOn, Command::DisableVoltage | Command::QuickStop) => {
                (S::SwitchOnDisabled, 7)
            }
            (S::SwitchedOn, Command::EnableOperation) => (S::OperationEnabled, 4),
            (S::SwitchedOn, Command::Shutdown) => (S::ReadyToSwitchOn, 6),
            (S::SwitchedOn, Command::DisableVoltage | Command::QuickStop) => {
                (S::SwitchOnDisabled, 10)
            }
            (S::OperationEnabled, Command::SwitchOn) => (S::SwitchedOn, 5),
            (S::OperationEnabled, Command::Shutdown) => (S::ReadyToSwitchOn, 8),
            (S::OperationEnabled, Command::DisableVoltage) => (S::SwitchOnDisabled, 9),
            (S::OperationEnabled, Command::QuickStop) => (S::QuickStopActive, 11),
            (S::QuickStopActive, Command::DisableVoltage) => (S::SwitchOnDisabled, 12),
            (S::Fault, Command::FaultReset) => (S::SwitchOnDisabled, 15),
            _ => return None,
        };
        self.state = next;
        Some(transition)
    }

    /// Transition 13: a fault occurred (from any state but Fault).
    pub fn fault(&mut self) {
        if self.state != State::Fault {
            self.state = State::FaultReactionActive;
        }
    }

    /// A quick stop from a local input (a stop button wired to the drive): transition 11 from
    /// Operation enabled.
    pub fn quick_stop(&mut self) {
        if self.state == State::OperationEnabled {
            self.state = State::QuickStopActive;
        }
    }

    /// The automatic transitions once the drive is at rest: 14 (fault reaction done → Fault)
    /// and 12 (quick stop done → Switch on disabled, quick stop option code 2).
    pub fn settle(&mut self) -> Option<u8> {
        match self.state {
            State::FaultReactionActive => {
                self.state = State::Fault;
                Some(14)
            }
            State::QuickStopActive => {
                self.state = State::SwitchOnDisabled;
                Some(12)
            }
            _ => None,
        }
    }
}

/// The controlword a master sends to walk a drive in `state` towards Operation enabled, given
/// the controlword it sent last (a fault reset needs a rising edge: `0x00`, then `0x80`).
pub fn enable_controlword(state: State, last_sent: u16) -> u16 {
    match state {
        State::NotReadyToSwitchOn | State::SwitchOnDisabled => command::SHUTDOWN,
        State::ReadyToSwitchOn => command::SWITCH_ON,
        State::SwitchedOn | State::OperationEnabled => command::ENABLE_OPERATION,
        State::QuickStopActive | State::FaultReactionActive => command::DISABLE_VOLTAGE,
        State::Fault => {
            if last_sent & CW_FAULT_RESET != 0 {
                command::DISABLE_VOLTAGE
            } else {
                command::FAULT_RESET
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statusword_patterns_of_the_profile() {
        for (sw, s) in [
            (0x0000, State::NotReadyToSwitchOn),
            (0x0250, State::SwitchOnDisabled),
            (0x0231, State::ReadyToSwitchOn),
            (0x0233, State::SwitchedOn),
            (0x0637, State::OperationEnabled),
            (0x0217, State::QuickStopActive),
            (0x021F, State::FaultReactionActive),
            (0x0218, State::Fault),
            (0x0008, State::Fault),
        ] {
            assert_eq!(State::from_statusword(sw), Some(s), "0x{sw:04X}");
        }
        for s in [
            State::NotReadyToSwitchOn,
            State::SwitchOnDisabled,
            State::ReadyToSwitchOn,
            State::SwitchedOn,
            State::OperationEnabled,
            State::QuickStopActive,
            State::FaultReactionActive,
            State::Fault,
        ] {
            assert_eq!(
                State::from_statusword(s.statusword_bits() | SW_REMOTE),
                Some(s)
            );
        }
        assert_eq!(State::from_statusword(0x0001), None);
        assert_eq!(Statusword(0x0637).to_string(), "0x0637 (Operation enabled)");
    }

    #[test]
    fn controlword_decoding() {
        let c = |cw| Command::from_controlword(cw, 0);
        assert_eq!(c(0x06), Command::Shutdown);
        assert_eq!(c(0x07), Command::SwitchOn);
        assert_eq!(c(0x0F), Command::EnableOperation);
        assert_eq!(c(0x00), Command::DisableVoltage);
        assert_eq!(c(0x0D), Command::DisableVoltage, "bit 1 clear wins");
        assert_eq!(c(0x02), Command::QuickStop);
        assert_eq!(c(0x0B), Command::QuickStop);
        assert_eq!(c(0x80), Command::FaultReset);
        assert_eq!(
            Command::from_controlword(0x80, 0x80),
            Command::DisableVoltage,
            "no edge, no reset"
        );
    }

    #[test]
    fn master_and_device_reach_operation_enabled_with_0x06_0x07_0x0f() {
        let mut d = DeviceStateMachine::new();
        d.boot();
        let mut sent = Vec::new();
        let mut last = 0;
        for _ in 0..10 {
            let cw = enable_controlword(d.state(), last);
            if d.state() == State::OperationEnabled {
                break;
            }
            sent.push(cw);
            d.on_controlword(cw);
            last = cw;
        }
        assert_eq!(sent, vec![0x06, 0x07, 0x0F]);
        assert_eq!(d.state(), State::OperationEnabled);
    }

    #[test]
    fn every_transition_of_the_table() {
        let at = |s: State| {
            let mut d = DeviceStateMachine::new();
            d.state = s;
            d
        };
        use State as S;
        for (from, cw, to, t) in [
            (S::SwitchOnDisabled, 0x06, S::ReadyToSwitchOn, Some(2)),
            (S::ReadyToSwitchOn, 0x07, S::SwitchedOn, Some(3)),
            (S::ReadyToSwitchOn, 0x0F, S::OperationEnabled, Some(34)),
            (S::SwitchedOn, 0x0F, S::OperationEnabled, Some(4)),
            (S::OperationEnabled, 0x07, S::SwitchedOn, Some(5)),
            (S::SwitchedOn, 0x06, S::ReadyToSwitchOn, Some(6)),
            (S::ReadyToSwitchOn, 0x00, S::SwitchOnDisabled, Some(7)),
            (S::ReadyToSwitchOn, 0x02, S::SwitchOnDisabled, Some(7)),
            (S::OperationEnabled, 0x06, S::ReadyToSwitchOn, Some(8)),
            (S::OperationEnabled, 0x00, S::SwitchOnDisabled, Some(9)),
            (S::SwitchedOn, 0x00, S::SwitchOnDisabled, Some(10)),
            (S::SwitchedOn, 0x02, S::SwitchOnDisabled, Some(10)),
            (S::OperationEnabled, 0x02, S::QuickStopActive, Some(11)),
            (S::QuickStopActive, 0x00, S::SwitchOnDisabled, Some(12)),
            (S::Fault, 0x80, S::SwitchOnDisabled, Some(15)),
            (S::SwitchOnDisabled, 0x0F, S::SwitchOnDisabled, None),
            (S::SwitchOnDisabled, 0x07, S::SwitchOnDisabled, None),
            (S::Fault, 0x0F, S::Fault, None),
        ] {
            let mut d = at(from);
            assert_eq!(d.on_controlword(cw), t, "{from} + 0x{cw:02X}");
            assert_eq!(d.state(), to, "{from} + 0x{cw:02X}");
        }
        // 13, 14: fault; 15 needs an edge.
        let mut d = at(S::OperationEnabled);
        d.fault();
        assert_eq!(d.state(), S::FaultReactionActive);
        assert_eq!(d.settle(), Some(14));
        assert_eq!(d.state(), S::Fault);
        assert_eq!(enable_controlword(S::Fault, 0x0F), 0x80);
        assert_eq!(enable_controlword(S::Fault, 0x80), 0x00);
        d.last_controlword = 0x80;
        assert_eq!(d.on_controlword(0x80), None, "held high: no edge");
        d.on_controlword(0x00);
        assert_eq!(d.on_controlword(0x80), Some(15));
        // 12 automatic after a quick stop.
        let mut d = at(S::QuickStopActive);
        assert_eq!(d.settle(), Some(12));
        assert_eq!(d.state(), S::SwitchOnDisabled);
    }
}
