//! The master-side CiA 402 logic driving the device-side state machine over PDO frames.

use sono_canopen::NodeId;
use sono_canopen::cia402::{
    DeviceDrive, DriveMaster, DriveState, Goal, QuickStopOption, controlword,
};
use sono_canopen::pdo::{Rpdo1, Tpdo1};

struct Loop {
    node: NodeId,
    master: DriveMaster,
    drive: DeviceDrive,
    position: i32,
    controlwords: Vec<u16>,
}

impl Loop {
    fn new(option: QuickStopOption) -> Self {
        Self {
            node: NodeId::new(1).unwrap(),
            master: DriveMaster::new(),
            drive: DeviceDrive::new(option),
            position: 1234,
            controlwords: Vec::new(),
        }
    }

    /// One SYNC cycle: TPDO1 up, RPDO1 down, both through real frames.
    fn tick(&mut self, target: i32) -> DriveState {
        let up = Tpdo1 {
            statusword: self.drive.statusword(),
            position_actual: self.position,
        }
        .encode(self.node);
        let fb = Tpdo1::decode(&up).unwrap();
        self.master.on_statusword(fb.statusword).unwrap();
        let down = self
            .master
            .command(target, fb.position_actual)
            .encode(self.node);
        let cmd = Rpdo1::decode(&down).unwrap();
        self.controlwords.push(cmd.controlword);
        let state = self.drive.on_controlword(cmd.controlword);
        if state == DriveState::OperationEnabled {
            self.position = cmd.target_position;
        }
        state
    }

    fn run_until(&mut self, goal: Goal, max_ticks: usize) -> usize {
        self.master.set_goal(goal);
        for i in 1..=max_ticks {
            self.tick(self.position + 10);
            let up = self.drive.statusword();
            self.master.on_statusword(up).unwrap();
            if self.master.goal_reached() {
                return i;
            }
        }
        panic!(
            "goal {goal:?} not reached; state {:?}, controlwords {:x?}",
            self.drive.state(),
            self.controlwords
        );
    }
}

#[test]
fn master_enables_a_drive_from_switch_on_disabled_in_three_ticks() {
    let mut l = Loop::new(QuickStopOption::ThenSwitchOnDisabled);
    assert_eq!(l.drive.state(), DriveState::SwitchOnDisabled);
    assert_eq!(l.run_until(Goal::Enabled, 10), 3);
    assert_eq!(
        l.controlwords,
        [
            controlword::SHUTDOWN,
            controlword::SWITCH_ON,
            controlword::ENABLE_OPERATION
        ]
    );
    assert_eq!(l.drive.state(), DriveState::OperationEnabled);
}

#[test]
fn positions_reach_the_drive_only_once_it_is_enabled() {
    let mut l = Loop::new(QuickStopOption::ThenSwitchOnDisabled);
    l.master.set_goal(Goal::Enabled);
    let down = l.master.command(99_999, 1234);
    assert_eq!(
        down.target_position, 1234,
        "no statusword yet: hold the actual position"
    );
    l.run_until(Goal::Enabled, 10);
    assert_eq!(
        l.master.enabled().map(|e| e.command(5000)),
        Some(Rpdo1 {
            controlword: 0x000F,
            target_position: 5000
        })
    );
    l.tick(7000);
    assert_eq!(l.position, 7000);
}

#[test]
fn quick_stop_then_the_drive_ends_switch_on_disabled_and_re_enables() {
    let mut l = Loop::new(QuickStopOption::ThenSwitchOnDisabled);
    l.run_until(Goal::Enabled, 10);
    l.master.set_goal(Goal::QuickStop);
    assert_eq!(l.tick(0), DriveState::QuickStopActive);
    assert_eq!(*l.controlwords.last().unwrap(), controlword::QUICK_STOP);
    l.drive.quick_stop_complete();
    assert_eq!(l.drive.state(), DriveState::SwitchOnDisabled);
    assert!(l.run_until(Goal::Enabled, 10) <= 4);
}

#[test]
fn quick_stop_held_by_the_drive_is_left_through_disable_voltage() {
    let mut l = Loop::new(QuickStopOption::StayInQuickStop);
    l.run_until(Goal::Enabled, 10);
    l.drive.quick_stop(); // local: connection lost with 0x6007 = 3
    assert_eq!(l.drive.state(), DriveState::QuickStopActive);
    l.controlwords.clear();
    l.run_until(Goal::Enabled, 10);
    assert_eq!(l.controlwords[0], controlword::DISABLE_VOLTAGE);
    assert_eq!(l.drive.state(), DriveState::OperationEnabled);
}

#[test]
fn a_fault_is_latched_until_a_fault_reset_edge() {
    let mut l = Loop::new(QuickStopOption::ThenSwitchOnDisabled);
    l.run_until(Goal::Enabled, 10);
    l.drive.fault();
    assert_eq!(l.tick(0), DriveState::FaultReactionActive);
    l.drive.fault_reaction_complete();
    for _ in 0..5 {
        assert_eq!(
            l.tick(0),
            DriveState::Fault,
            "Enabled alone never resets a fault"
        );
    }
    l.controlwords.clear();
    l.run_until(Goal::FaultReset, 4);
    assert_eq!(l.controlwords[0], controlword::FAULT_RESET);
    assert_eq!(l.drive.state(), DriveState::SwitchOnDisabled);
    l.run_until(Goal::Enabled, 10);
}

#[test]
fn a_fault_reset_edge_that_the_drive_misses_is_repeated() {
    let mut master = DriveMaster::new();
    master.set_goal(Goal::FaultReset);
    master.on_statusword(0x0208).unwrap();
    let cws: Vec<u16> = (0..4).map(|_| master.next_controlword()).collect();
    assert_eq!(cws, [0x0080, 0x0000, 0x0080, 0x0000]);
}

#[test]
fn disabling_goes_through_disable_operation_first() {
    let mut l = Loop::new(QuickStopOption::ThenSwitchOnDisabled);
    l.run_until(Goal::Enabled, 10);
    l.controlwords.clear();
    assert_eq!(l.run_until(Goal::Disabled, 10), 2);
    assert_eq!(
        l.controlwords,
        [controlword::SWITCH_ON, controlword::DISABLE_VOLTAGE]
    );
    assert!(!l.drive.power_enabled());
}
