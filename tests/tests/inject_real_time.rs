//! `rig inject` from a second process on a running real-time rig: the `hang` fault (the
//! `rig inject` process is the tracer of the service's main thread, which is not its child)
//! and the `error-frame` fault (SocketCAN-style controller state on the virtual bus). Each
//! test runs its own rig on its own domain and virtual bus. Timeouts bound a hang only;
//! nothing asserts how fast anything ran: a hang is ended by Ctrl-C once it was observed,
//! and the supervisor's own hang bound is raised above anything this host's stalls reach.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_contract::ipc::{Domain, Reader};
use rig_contract::{FAULT, Fault, FaultCode, SERVICE_STATUS, ServiceId, ServiceStatus, Severity};
use rig_tests::{
    Proc, TestDomain, bin_path, recorded_faults, run_rig, shm_files, start_real_time_rig,
};
use std::process::Command;
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(240);
const SHIPPED: &str = include_str!("../../rig-config/scenarios/uncooperative-assistive.toml");

/// The shipped scenario with `config` lines in its `[config]` table, written into a file.
fn scenario_file(tag: &str, config: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("rig-inject-{}-{tag}.toml", std::process::id()));
    let text = SHIPPED.replace("[driver]", &format!("[config]\n{config}\n\n[driver]"));
    std::fs::write(&path, text).unwrap();
    path
}

/// Reads `reader` until `n` more messages of which `keep` holds have arrived (bounded by
/// [`HANG`], a hang bound only).
fn next<T: rig_contract::ipc::Stamped>(
    reader: &mut Reader<T>,
    n: usize,
    keep: impl Fn(&T) -> bool,
) -> Vec<T> {
    let start = Instant::now();
    let mut got = Vec::new();
    while got.len() < n {
        assert!(start.elapsed() < HANG, "only {got:?} within {HANG:?}");
        reader.wait(Duration::from_millis(100)).unwrap();
        reader
            .drain(|m| {
                if keep(&m) {
                    got.push(m);
                }
            })
            .unwrap();
    }
    got
}

/// The state letter of thread `tid` of `pid` in /proc (`t`: stopped by its tracer).
fn thread_state(pid: i32, tid: i32) -> char {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).unwrap();
    stat[stat.rfind(')').unwrap() + 2..].chars().next().unwrap()
}

/// `TracerPid` of `pid` (0: not traced).
fn tracer_of(pid: i32) -> i32 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("TracerPid:"))
        .unwrap()
        .trim()
        .parse()
        .unwrap()
}

fn stop_rig(mut rig: Proc, domain: TestDomain, pids: &[(String, i32)]) -> String {
    let status = rig.interrupt(HANG).expect("rig exits on SIGINT");
    let rest = rig.rest_of_stdout();
    print!("{rest}");
    assert!(status.success(), "{status}");
    assert!(rest.contains("safe state: motor output zero"), "{rest}");
    assert!(!rest.contains("were killed"), "{rest}");
    for (name, pid) in pids {
        // SAFETY: signal 0 only checks whether the pid exists.
        let exists = unsafe { libc::kill(*pid, 0) } == 0;
        assert!(!exists, "{name} (pid {pid}) still runs");
    }
    assert!(
        shm_files(domain.name()).is_empty(),
        "{:?}",
        shm_files(domain.name())
    );
    domain.finish();
    rest
}

#[test]
fn rig_inject_hangs_the_main_thread_while_the_heartbeat_beats_and_detaches_on_ctrl_c_and_at_the_end()
 {
    let domain = TestDomain::new("inj-hang");
    // The supervisor's own hang bound (2 s in the presets: it would stop the rig) raised,
    // so that the hang lasts until this test ends it.
    let scenario = scenario_file("hang", "host.supervisor.heartbeat_silent_after_s = 60.0");
    let (rig, pids) = start_real_time_rig(&domain, &["--scenario", scenario.to_str().unwrap()]);
    let plant = pids.iter().find(|(n, _)| n == "plant").unwrap().1;
    let ipc = Domain::open(domain.name(), "inject-test").unwrap();
    let mut beats: Reader<ServiceStatus> = ipc.reader(SERVICE_STATUS).unwrap();
    let of_plant = |s: &ServiceStatus| s.service == ServiceId::Plant as u8;
    // The loop runs: a later beat's count moved past an earlier one's (not necessarily the
    // very next beat's: a loaded host may starve the main thread for a beat period).
    let first = next(&mut beats, 1, of_plant)[0].iterations;
    next(&mut beats, 1, |s| of_plant(s) && s.iterations > first);

    // 1. A hang without an end: ended by Ctrl-C.
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "hang",
        "--service",
        "plant",
        "--for",
        "100000",
    ]);
    let mut inject = Proc::spawn("rig inject", cmd);
    inject.wait_for_line(&format!("main thread of plant (pid {plant}) stopped"), HANG);
    // Traced by `rig inject`, not by its parent; the main thread stopped, the others not.
    assert_ne!(tracer_of(plant), 0);
    assert_ne!(tracer_of(plant), std::process::id() as i32);
    assert_eq!(thread_state(plant, plant), 't');
    let others: Vec<char> = std::fs::read_dir(format!("/proc/{plant}/task"))
        .unwrap()
        .map(|e| {
            e.unwrap()
                .file_name()
                .to_string_lossy()
                .parse::<i32>()
                .unwrap()
        })
        .filter(|&tid| tid != plant)
        .map(|tid| thread_state(plant, tid))
        .collect();
    assert!(
        !others.is_empty() && others.iter().all(|&s| s != 't'),
        "{others:?}"
    );
    // Heartbeats keep coming (the heartbeat thread), the loop's iterations stand still.
    // Only beats stamped after this instant count: the reader may still hold beats sent
    // before the stop, whose iterations moved. The heartbeat stamps with CLOCK_MONOTONIC
    // (`rig_core::monotonic_ns`, also in lock-step) and then reads the counter, so a beat
    // stamped after the stop was observed carries the frozen count.
    let stopped_ns = rig_core::monotonic_ns();
    let hung = next(&mut beats, 3, |s| of_plant(s) && s.stamp.t_ns > stopped_ns);
    assert_eq!(thread_state(plant, plant), 't', "still hung after {hung:?}");
    assert!(
        hung.iter().all(|b| b.iterations == hung[0].iterations),
        "{hung:?}"
    );
    let status = inject.interrupt(HANG).expect("rig inject exits on SIGINT");
    let out = inject.rest_of_stdout();
    print!("{out}");
    assert!(status.success(), "{status}");
    assert!(out.contains("detached (PTRACE_DETACH)"), "{out}");
    assert!(
        out.contains("interrupted: the fault was ended early"),
        "{out}"
    );
    assert_eq!(tracer_of(plant), 0, "detached");
    // The loop runs again: the count moved past the frozen one (a beat with a larger count
    // was necessarily taken after the thread went on, whenever it was read).
    let frozen = hung[2].iterations;
    next(&mut beats, 1, |s| of_plant(s) && s.iterations > frozen);

    // 2. A hang with its window: detached at its end by `rig inject` itself.
    let out = run_rig(&[
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "hang",
        "--service",
        "plant",
        "--for",
        "0.6",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("PTRACE_EVENT_STOP (128)"), "{text}");
    assert!(text.contains("detached (PTRACE_DETACH)"), "{text}");
    assert_eq!(tracer_of(plant), 0);
    // The loop runs again after the detach: a beat stamped after it, then one whose count
    // moved past that beat's. (A beat read first may have been sent before the hang, and
    // a count past it would then not prove anything about the time after the detach.)
    let detached_ns = rig_core::monotonic_ns();
    let last = next(&mut beats, 1, |s| of_plant(s) && s.stamp.t_ns > detached_ns)[0].iterations;
    next(&mut beats, 1, |s| of_plant(s) && s.iterations > last);

    drop(beats);
    drop(ipc);
    // The plant stops on the supervisor's SIGTERM as usual (not killed as a straggler).
    let rest = stop_rig(rig, domain, &pids);
    assert!(!rest.contains("rig: plant ended with"), "{rest}");
    let _ = std::fs::remove_file(scenario);
}

#[test]
fn rig_inject_error_frame_bus_off_latches_and_ends_at_the_restart_frame() {
    let domain = TestDomain::new("inj-boff");
    let dir = std::env::temp_dir().join(format!("rig-inj-boff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (rig, pids) = start_real_time_rig(&domain, &["--record", dir.to_str().unwrap()]);
    let ipc = Domain::open(domain.name(), "inject-test").unwrap();
    let mut faults: Reader<Fault> = ipc.reader(FAULT).unwrap();
    let out = run_rig(&[
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "error-frame",
        "--error",
        "bus-off",
        "--for",
        "0.2",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("error frame bus-off (class 0x40) sent"),
        "{text}"
    );
    assert!(
        text.contains("error frame bus-off ended (class 0x100"),
        "{text}"
    );
    // The sensors read both: bus-off (SAFETY, detail = the class) and its end at the
    // restart (detail = CAN_ERR_RESTARTED); the motor driver latched.
    let bus_off =
        |f: &Fault| f.code == FaultCode::BusOff as u8 && f.source == ServiceId::Sensors as u8;
    let ev = next(&mut faults, 2, bus_off);
    assert!(ev[0].active && ev[0].detail == 0x40, "{ev:?}");
    assert_eq!(ev[0].severity, Severity::Safety as u8);
    assert!(!ev[1].active && ev[1].detail == 0x100, "{ev:?}");
    assert!(ev[0].stamp.t_ns < ev[1].stamp.t_ns, "{ev:?}");
    let (onset, end) = (ev[0].stamp.t_ns, ev[1].stamp.t_ns);
    // `rig status` says latched: from SafetyState, which cannot age out.
    let st = run_rig(&["status", "--domain", domain.name()]);
    let status = String::from_utf8_lossy(&st.stdout);
    assert!(status.contains("SAFE STATE LATCHED"), "{status}");
    drop(faults);
    drop(ipc);
    stop_rig(rig, domain, &pids);
    // The motor driver was latched by the end of the bus-off and not reset: checked in the
    // recording (lossless). On this host the latch may also have come from a stall's
    // timeout before the bus-off was read.
    let recorded = recorded_faults(&dir);
    let driver = ServiceId::MotorDriver as u8;
    let latched = recorded
        .iter()
        .find(|f| f.source == driver && f.code == FaultCode::Latched as u8)
        .unwrap_or_else(|| panic!("the motor driver never latched: {recorded:?}"));
    assert!(latched.t_ns <= end, "{latched:?}, bus-off ended at {end}");
    if latched.detail == FaultCode::BusOff as u64 {
        // Latched by the bus-off itself: the latch carries its cause's stamp and source.
        assert_eq!(latched.t_ns, onset, "{latched:?}");
        assert_eq!(
            latched.value,
            f64::from(ServiceId::Sensors as u8),
            "{latched:?}"
        );
    }
    assert!(
        !recorded
            .iter()
            .any(|f| f.code == FaultCode::Reset as u8 && f.t_ns >= latched.t_ns),
        "{recorded:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
