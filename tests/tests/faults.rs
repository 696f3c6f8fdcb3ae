#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fault injection through `rig up` (issue #3): a scenario file's `[[faults]]` applied by the
//! supervisor to the five processes in lock-step, recorded with `--record`. Each test asserts
//! the documented reaction (docs/safety.md): the fault code and its source on
//! rig/safety/fault, the motor driver's latch and its bound in 1 kHz cycles, the motor
//! commands on the bus from then on, and that the recording is complete (nothing lost) with
//! the rig's state stream up to the fault bit-identical to a run without faults.

use rig_contract::{FaultCode, ServiceId};
use rig_tests::{TestDomain, bin_path};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SHIPPED: &str = include_str!("../../rig-config/scenarios/uncooperative-assistive.toml");
const MS: u64 = 1_000_000;

struct Run {
    out: Output,
    dir: PathBuf,
    _domain: TestDomain,
}

impl Run {
    fn stdout(&self) -> String {
        String::from_utf8_lossy(&self.out.stdout).into_owned()
    }

    /// (t_ns, source, code, active) of every fault message.
    fn faults(&self) -> Vec<(u64, u8, u8, bool)> {
        rig_tests::recorded_faults(&self.dir)
            .into_iter()
            .map(|f| (f.t_ns, f.source, f.code, f.active))
            .collect()
    }

    /// (t_ns, source, severity, active, detail) of every fault message of `code`.
    fn events(&self, code: u8) -> Vec<(u64, u8, u8, bool, u64)> {
        rig_tests::recorded_faults(&self.dir)
            .into_iter()
            .filter(|f| f.code == code)
            .map(|f| (f.t_ns, f.source, f.severity, f.active, f.detail))
            .collect()
    }

    /// (t_ns, candump id, data) of every error frame in can.log (candump writes an error
    /// frame's id as CAN_ERR_FLAG 0x20000000 | its class).
    fn error_frames(&self) -> Vec<(u64, String, String)> {
        let text = std::fs::read_to_string(self.dir.join("can.log")).unwrap();
        text.lines()
            .filter_map(|line| {
                let mut w = line.split_whitespace();
                let t: f64 = w.next()?.trim_matches(['(', ')']).parse().ok()?;
                let (id, data) = w.nth(1)?.split_once('#')?;
                let raw = u32::from_str_radix(id, 16).ok()?;
                (id.len() == 8 && raw & 0x2000_0000 != 0)
                    .then(|| ((t * 1e9).round() as u64, id.to_string(), data.to_string()))
            })
            .collect()
    }

    /// (state code, iterations) of every heartbeat of `service` (its ServiceId code), in
    /// the order received.
    fn heartbeats(&self, service: u8) -> Vec<(u8, u64)> {
        let text = std::fs::read_to_string(self.dir.join("service_status.csv")).unwrap();
        text.lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|c| c[2].parse::<u8>().unwrap() == service)
            .map(|c| (c[3].parse().unwrap(), c[4].parse().unwrap()))
            .collect()
    }

    /// The first onset of `code`: (t_ns, source).
    fn onset(&self, code: u8) -> Option<(u64, u8)> {
        self.faults()
            .into_iter()
            .find(|f| f.2 == code && f.3)
            .map(|f| (f.0, f.1))
    }

    /// (t_ns, mode code, duty) of every MotorCommand frame in can.log.
    fn motor_commands(&self) -> Vec<(u64, u8, f64)> {
        let text = std::fs::read_to_string(self.dir.join("can.log")).unwrap();
        text.lines()
            .filter_map(|line| {
                let mut w = line.split_whitespace();
                let t: f64 = w
                    .next()?
                    .trim_matches(|c| c == '(' || c == ')')
                    .parse()
                    .ok()?;
                let (id, data) = w.nth(1)?.split_once('#')?;
                if id != "202" {
                    return None;
                }
                let bytes: Vec<u8> = (0..data.len() / 2)
                    .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
                    .collect();
                let f = rig_can::CanFrame::standard(0x202, &bytes).unwrap();
                match rig_protocol::decode_any(f.id(), f.data()) {
                    Ok((rig_protocol::Message::MotorCommand(c), _)) => {
                        Some(((t * 1e9).round() as u64, c.mode as u8, c.duty))
                    }
                    _ => None,
                }
            })
            .collect()
    }

    /// rig_state.csv rows (header skipped) with t_ns < `until_ns`.
    fn states_before(&self, until_ns: u64) -> Vec<String> {
        states_before(&self.dir, until_ns)
    }
}

fn states_before(dir: &Path, until_ns: u64) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("rig_state.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| {
            l.split(',')
                .nth(1)
                .and_then(|t| t.parse::<u64>().ok())
                .is_some_and(|t| t < until_ns)
        })
        .map(str::to_string)
        .collect()
}

/// `rig up` in lock-step for 1 s of the shipped uncooperative-assistive scenario plus
/// `extra` (`[[faults]]` entries; `config`: lines of a `[config]` table), recorded.
fn run(tag: &str, config: &str, faults: &str) -> Run {
    let domain = TestDomain::new(tag);
    let root = std::env::temp_dir().join(format!("rig-faults-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let text = SHIPPED.replace("[driver]", &format!("[config]\n{config}\n\n[driver]"));
    let scenario = root.join("scenario.toml");
    std::fs::write(&scenario, format!("{text}\n{faults}\n")).unwrap();
    let dir = root.join("run");
    let out = Command::new(bin_path("rig"))
        .args([
            "up",
            "--domain",
            domain.name(),
            "--scenario",
            scenario.to_str().unwrap(),
            "--clock",
            "lock-step",
            "--duration",
            "1",
            "--record",
            dir.to_str().unwrap(),
            "--no-socketcand",
            "--status-every",
            "0",
        ])
        .output()
        .expect("run rig");
    println!(
        "rig up ({tag}):\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Run {
        out,
        dir,
        _domain: domain,
    }
}

/// The same 1 s without faults (`rig sim`, which `rig up`'s lock-step stream equals).
fn baseline() -> PathBuf {
    static ONCE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("rig-faults-{}-baseline", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let ok = Command::new(bin_path("rig"))
            .args(["sim", "--duration", "1", "--out", dir.to_str().unwrap()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "rig sim");
        dir
    })
    .clone()
}

fn assert_complete_and_equal_until(r: &Run, from_ns: u64) {
    let text = r.stdout();
    // No data lost: complete, or (a run a service's death ended, which is never reported
    // complete) every sample and frame there and only the run's end abnormal.
    assert!(
        text.contains("complete: no sample or frame lost")
            || (text.contains("NOT proven complete: run ended: service")
                && text
                    .contains("ended cleanly, not cut, recorder lost 0 (CAN 0), sequence gaps 0")),
        "the recording holds every sample and frame:\n{text}"
    );
    let recorded = r.states_before(from_ns);
    let expected = states_before(&baseline(), from_ns);
    assert_eq!(recorded.len() as u64, from_ns / MS, "one state per cycle");
    assert!(
        recorded == expected,
        "rig states before the fault differ from the run without faults"
    );
}

/// After `latched_ns` + 1 cycle every MotorCommand frame is Disabled (mode 0) with duty 0.
fn assert_motor_off_from(r: &Run, latched_ns: u64) {
    let cmds = r.motor_commands();
    let after: Vec<_> = cmds.iter().filter(|c| c.0 > latched_ns).collect();
    assert!(!after.is_empty(), "motor commands after the latch");
    for c in after {
        assert_eq!((c.1, c.2), (0, 0.0), "command at {} ns", c.0);
    }
    assert!(
        cmds.iter().any(|c| c.0 < latched_ns && c.1 == 1),
        "the motor was driven before"
    );
}

const STEERING_TIMEOUT: u8 = 1;
const STEERING_E2E: u8 = 3;
const MOTOR_STATE_TIMEOUT: u8 = 6;
const ESTOP: u8 = 15;
const LATCHED: u8 = 19;
const BABBLE_LOOP_ID: u8 = 22;
const BABBLE_OTHER_ID: u8 = 23;
const BUS_OFF: u8 = 24;
const ERROR_PASSIVE: u8 = 25;
const SENSORS: u8 = 1;
const MOTOR_DRIVER: u8 = 2;
const WARNING: u8 = 1;
const SAFETY: u8 = 2;
const RUNNING: u8 = 1;

#[test]
fn dropped_steering_frames_latch_within_11_cycles_and_nothing_recorded_is_lost() {
    let r = run(
        "drop",
        "",
        "[[faults]]\nname = \"lose-steering\"\nkind = \"drop\"\nfrom_s = 0.5\nuntil_s = 0.7\nprobability = 1.0\nids = [0x183]\n",
    );
    assert!(r.out.status.success());
    let (t, src) = r.onset(STEERING_TIMEOUT).expect("steering-timeout");
    assert_eq!(src, SENSORS);
    assert!(
        t - 500 * MS <= 11 * MS,
        "detected {} ms after",
        (t - 500 * MS) / MS
    );
    let (latched, _) = r.onset(LATCHED).expect("latched");
    assert_eq!(latched, t, "latched in the detecting cycle");
    assert_motor_off_from(&r, latched);
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn corrupted_steering_frames_latch_an_e2e_burst_deterministically() {
    let faults = "[[faults]]\nname = \"noisy-steering\"\nkind = \"corrupt\"\nfrom_s = 0.4\nuntil_s = 0.9\nprobability = 0.2\nbits = 2\nids = [0x183]\nseed = 42\n";
    let a = run("corrupt-a", "", faults);
    let b = run("corrupt-b", "", faults);
    assert!(a.out.status.success());
    let (t, src) = a.onset(STEERING_E2E).expect("steering-e2e-burst");
    assert_eq!(src, SENSORS);
    assert!((400 * MS..500 * MS).contains(&t), "at {t} ns");
    let (latched, _) = a.onset(LATCHED).unwrap();
    assert_eq!(latched, t);
    assert_motor_off_from(&a, latched);
    assert_complete_and_equal_until(&a, 400 * MS);
    assert_eq!(
        a.faults(),
        b.faults(),
        "same seed, same faults at the same cycles"
    );
    assert_eq!(a.states_before(1_000 * MS), b.states_before(1_000 * MS));
}

#[test]
fn a_silent_motor_node_latches_the_motor_state_timeout_within_11_cycles() {
    let r = run(
        "silence",
        "",
        "[[faults]]\nname = \"motor-silent\"\nkind = \"silence\"\nnode = \"motor\"\nfrom_s = 0.5\nuntil_s = 0.6\n",
    );
    assert!(r.out.status.success());
    let (t, src) = r.onset(MOTOR_STATE_TIMEOUT).expect("motor-state-timeout");
    assert_eq!(src, MOTOR_DRIVER);
    assert!(t - 500 * MS <= 11 * MS);
    assert_eq!(r.onset(LATCHED).unwrap().0, t);
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn a_node_babbling_an_estop_id_latches_in_the_cycle() {
    let r = run(
        "babble",
        "",
        "[[faults]]\nname = \"steering-babbles\"\nkind = \"babble\"\nnode = \"steering\"\nframe_id = 0x003\nrate_hz = 5000.0\nfrom_s = 0.5\nuntil_s = 0.6\n",
    );
    assert!(r.out.status.success());
    let (t, src) = r.onset(ESTOP).expect("e-stop");
    assert_eq!(src, MOTOR_DRIVER);
    assert_eq!(
        t,
        500 * MS,
        "the frames sent before step 500 are read in it"
    );
    assert_eq!(r.onset(LATCHED).unwrap().0, t);
    assert_motor_off_from(&r, t);
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn a_node_babbling_a_heartbeat_id_is_a_babble_warning_within_two_cycles() {
    let r = run(
        "babble-hb",
        "",
        "[[faults]]\nname = \"steering-babbles-heartbeats\"\nkind = \"babble\"\nnode = \"steering\"\nframe_id = 0x703\nrate_hz = 5000.0\nfrom_s = 0.5\nuntil_s = 0.6\n",
    );
    assert!(r.out.status.success());
    // A bound of 3 per 100 ms window. The babble's first step carries 1 frame (the injector
    // accumulates rate × step from from_s), then 5 per step: the node's own heartbeat of
    // 0.403 s, the babbled frame of 0.500 s and the first two of 0.501 s make 4 > 3, so
    // it is detected in the second babbled step (the fault's stamp is the frame's); a
    // warning, no latch.
    let (t, src) = r.onset(BABBLE_OTHER_ID).expect("babble-other-id");
    assert_eq!(src, SENSORS);
    assert_eq!(t, 501 * MS);
    assert!(r.onset(LATCHED).is_none(), "{:?}", r.faults());
    assert!(r.onset(BABBLE_LOOP_ID).is_none());
    // It ends once the window (100 ms) no longer holds more than 3 frames of the id.
    let ended = r
        .faults()
        .into_iter()
        .find(|f| f.2 == BABBLE_OTHER_ID && !f.3)
        .expect("babble-other-id ended");
    assert!(
        ended.0 > 600 * MS && ended.0 <= 701 * MS,
        "ended at {} ns",
        ended.0
    );
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn a_paused_service_is_named_hung_and_the_rig_stops_in_the_safe_state() {
    let r = run(
        "pause",
        "host.supervisor.lockstep_phase_timeout_s = 3.0",
        "[[faults]]\nname = \"freeze-sensors\"\nkind = \"pause\"\nservice = \"sensors\"\nfrom_s = 0.5\nuntil_s = 0.9\n",
    );
    assert!(!r.out.status.success(), "a hung service fails the run");
    let text = r.stdout() + &String::from_utf8_lossy(&r.out.stderr);
    assert!(
        text.contains("service sensors hung (no answer to lock-step step 500"),
        "{text}"
    );
    // The supervisor's fault, in its log (and recorded).
    assert!(
        text.contains("SAFETY service-hung from rig detail 1"),
        "service-hung naming sensors (ServiceId 1)"
    );
    assert!(!text.contains("service-dead"));
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn a_killed_service_is_named_dead() {
    let r = run(
        "kill",
        "",
        "[[faults]]\nname = \"kill-plant\"\nkind = \"kill\"\nservice = \"plant\"\nfrom_s = 0.5\nuntil_s = 0.51\n",
    );
    assert!(!r.out.status.success());
    let text = r.stdout() + &String::from_utf8_lossy(&r.out.stderr);
    assert!(
        text.contains("service plant died (killed by signal 9 (SIGKILL))"),
        "{text}"
    );
    assert!(
        text.contains("SAFETY service-dead from rig detail 3"),
        "service-dead naming the plant (ServiceId 3)"
    );
    // Recorded, stamped with the simulated time of the step the death ended (the kill at
    // 0.5 s; the runner's watch sees the exit within a poll period, not the phase timeout),
    // and shown in the final status.
    let rig_src = ServiceId::Supervisor as u8;
    let dead = r
        .faults()
        .into_iter()
        .find(|f| f.1 == rig_src && f.2 == FaultCode::ServiceDead as u8 && f.3)
        .unwrap_or_else(|| panic!("service-dead not recorded: {:?}", r.faults()));
    assert_eq!(dead.0, 500 * MS, "{dead:?}");
    assert!(
        text.contains("plant        DIED  killed by signal 9 (SIGKILL)"),
        "{text}"
    );
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn nan_values_on_the_topics_are_rejected_and_change_nothing() {
    let r = run(
        "nan",
        "",
        "[[faults]]\nname = \"nan-angle\"\nkind = \"topic-value\"\ntopic = \"sensor-sample\"\nfield = \"column_angle_rad\"\nvalue = nan\nfrom_s = 0.3\nuntil_s = 0.4\n\n[[faults]]\nname = \"nan-stiffness\"\nkind = \"topic-value\"\ntopic = \"impedance\"\nfield = \"stiffness_nm_per_rad\"\nvalue = nan\nfrom_s = 0.5\nuntil_s = 0.6\n\n[[faults]]\nname = \"negative-damping\"\nkind = \"topic-value\"\ntopic = \"impedance\"\nfield = \"damping_nms_per_rad\"\nvalue = -1e300\nfrom_s = 0.6\nuntil_s = 0.7\n",
    );
    assert!(r.out.status.success());
    assert!(r.faults().is_empty(), "{:?}", r.faults());
    // The plant rejected each rogue message (100 per window), the stream is unchanged.
    let text = r.stdout();
    let plant = text
        .lines()
        .find(|l| l.trim_start().starts_with("plant ") && l.contains("rejected"))
        .unwrap();
    assert!(plant.trim_end().ends_with("rejected 300"), "{plant}");
    // The recorder lost nothing; its completeness proof counts sequence numbers per topic,
    // not per publisher, so the rogue writer's numbers show as gaps (left to the recorder).
    assert!(text.contains("recorder lost 0 (CAN 0)") || text.contains("complete: no sample"));
    let recorded = r.states_before(1_000 * MS);
    assert_eq!(recorded.len(), 1_000);
    assert!(
        recorded == states_before(&baseline(), 1_000 * MS),
        "the rig's state stream is the fault-free run's"
    );
}

#[test]
fn a_bus_off_error_frame_latches_in_the_cycle_it_is_read_and_ends_at_the_restart() {
    let r = run(
        "error-bus-off",
        "",
        "[[faults]]\nname = \"host-bus-off\"\nkind = \"error-frame\"\nerror = \"bus-off\"\nfrom_s = 0.5\nuntil_s = 0.7\n",
    );
    assert!(r.out.status.success());
    // The injector's two frames, stamped with their steps' times, recorded as candump
    // error frames (CAN_ERR_FLAG | CAN_ERR_BUSOFF 0x40, then | CAN_ERR_RESTARTED 0x100).
    let frames = r.error_frames();
    let ids: Vec<(u64, &str)> = frames.iter().map(|f| (f.0, f.1.as_str())).collect();
    assert_eq!(ids, [(500 * MS, "20000040"), (700 * MS, "20000100")]);
    // bus-off (SAFETY, from the sensors, detail = the class) in the cycle the frame is read,
    // the latch in the same cycle; it ends at the restart frame.
    let ev = r.events(BUS_OFF);
    assert_eq!(
        ev,
        [
            (500 * MS, SENSORS, SAFETY, true, 0x40),
            (700 * MS, SENSORS, SAFETY, false, 0x100)
        ],
        "{:?}",
        r.faults()
    );
    let (latched, src) = r.onset(LATCHED).expect("latched");
    assert_eq!((latched, src), (500 * MS, MOTOR_DRIVER));
    // Latched until `rig reset`: every command after the onset is Disabled, also after the
    // restart.
    assert_motor_off_from(&r, latched);
    assert_complete_and_equal_until(&r, 500 * MS);
}

#[test]
fn an_error_passive_error_frame_is_a_warning_until_error_active_and_changes_no_state() {
    let r = run(
        "error-passive",
        "",
        "[[faults]]\nname = \"host-error-passive\"\nkind = \"error-frame\"\nerror = \"error-passive\"\nfrom_s = 0.5\nuntil_s = 0.7\n",
    );
    assert!(r.out.status.success());
    // CAN_ERR_CRTL with RX and TX passive (data[1] = 0x30), then CAN_ERR_CRTL_ACTIVE (0x40).
    let frames = r.error_frames();
    assert_eq!(
        frames,
        [
            (
                500 * MS,
                "20000004".to_string(),
                "0030000000000000".to_string()
            ),
            (
                700 * MS,
                "20000004".to_string(),
                "0040000000000000".to_string()
            )
        ]
    );
    // A warning from the sensors (detail = class << 8 | data[1]), ended at until_s.
    let ev = r.events(ERROR_PASSIVE);
    assert_eq!(
        ev,
        [
            (500 * MS, SENSORS, WARNING, true, 0x0430),
            (700 * MS, SENSORS, WARNING, false, 0x0440)
        ],
        "{:?}",
        r.faults()
    );
    assert!(r.onset(LATCHED).is_none(), "no latch: {:?}", r.faults());
    assert!(r.onset(BUS_OFF).is_none());
    assert_complete_and_equal_until(&r, 500 * MS);
    // A warning changes nothing in the loop: the whole state stream is the fault-free run's.
    assert!(
        r.states_before(1_000 * MS) == states_before(&baseline(), 1_000 * MS),
        "the rig's state stream is the fault-free run's"
    );
}

#[test]
fn a_hung_main_thread_keeps_its_heartbeat_is_named_hung_and_stops_after_the_detach() {
    let r = run(
        "hang",
        "host.supervisor.lockstep_phase_timeout_s = 3.0",
        "[[faults]]\nname = \"hang-sensors\"\nkind = \"hang\"\nservice = \"sensors\"\nfrom_s = 0.5\nuntil_s = 0.9\n",
    );
    assert!(!r.out.status.success(), "a hung service fails the run");
    let text = r.stdout() + &String::from_utf8_lossy(&r.out.stderr);
    // The supervisor (the sensors' parent and now their tracer) consumed the ptrace-stop:
    // its reaping did not take it for an exit, and the phase timed out.
    assert!(
        text.contains("PTRACE_EVENT_STOP (128), consumed by waitpid(__WALL)"),
        "{text}"
    );
    assert!(
        text.contains("service sensors hung (no answer to lock-step step 500"),
        "{text}"
    );
    assert!(!text.contains("stopped (not terminated)"), "{text}");
    assert!(text.contains("SAFETY service-hung from rig detail 1"));
    assert!(!text.contains("service-dead"));
    assert!(
        text.contains("(PTRACE_DETACH)"),
        "detached at the end of the run"
    );
    // Hung, not paused: the heartbeat thread beat on while the loop's iterations stood
    // still at the 500 steps done before the hang.
    let beats = r.heartbeats(SENSORS);
    let hung = beats.iter().filter(|b| *b == &(RUNNING, 500)).count();
    assert!(hung >= 2, "heartbeats during the hang: {beats:?}");
    assert!(beats.iter().all(|b| b.1 <= 501), "{beats:?}");
    // After the detach the main thread ran again: it stopped on the supervisor's SIGTERM
    // (the summary its main thread prints on the way out) and exited by itself (not
    // killed, exit 0). (Its last heartbeat, "stopping", may come after the recorder
    // stopped.)
    assert!(text.contains("sensors: stopped;"), "{text}");
    assert!(!text.contains("were killed"), "{text}");
    assert!(!text.contains("rig: sensors ended with"), "{text}");
    assert_complete_and_equal_until(&r, 500 * MS);
}
