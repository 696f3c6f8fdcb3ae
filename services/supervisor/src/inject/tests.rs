#![allow(clippy::unwrap_used, clippy::expect_used)]
use super::InjectError;
use super::bus::{babble_frame, bus_config, error_frames};
use super::checks::{RunInfo, refuse_ineffective, refuse_unsupported};
use super::cli::{InjectArgs, parse_error_class, parse_id, parse_kind, parse_node};
use super::ptrace::{Traced, alive, ptrace_error};
use rig_can::FrameKind;
use rig_config::BusSection;
use rig_config::faults::{FaultErrorClass, FaultInjection, FaultKind, FaultNode};
use rig_config::{DEFAULT_SCENARIO, Scenario};
use rig_contract::ServiceId;
use std::sync::atomic::AtomicU64;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[test]
fn bus_faults_map_to_a_windowed_configuration() {
    let mut f = FaultInjection::new("d", FaultKind::Drop, 1.0, 1.5);
    f.probability = Some(0.25);
    f.ids = vec![0x183];
    let c = bus_config(&f, 7, 0);
    assert_eq!(c.drop_probability, 0.25);
    assert_eq!(c.target_ids, vec![0x183]);
    assert_eq!(c.window, Some((1_000_000_000, 1_500_000_000)));
    assert_eq!(c.seed, 7);
    c.validate().unwrap();
    let mut s = FaultInjection::new("s", FaultKind::Silence, 0.0, 1.0);
    s.node = Some(FaultNode::Motor);
    let c = bus_config(&s, 0, 10);
    assert_eq!(c.silenced_ids, vec![0x002, 0x182, 0x702]);
    assert_eq!(c.window, Some((10, 1_000_000_010)));
}

#[test]
fn error_frames_report_the_controller_state_the_detector_reads() {
    let (on, off) = error_frames(FaultErrorClass::BusOff);
    let s = on.controller_state().unwrap();
    assert!(s.bus_off && !s.error_passive && !s.restarted);
    assert_eq!(on.kind(), FrameKind::Error(rig_can::error_class::BUSOFF));
    let s = off.controller_state().unwrap();
    assert!(s.restarted && !s.bus_off);
    let (on, off) = error_frames(FaultErrorClass::ErrorPassive);
    let s = on.controller_state().unwrap();
    assert!(s.error_passive && !s.bus_off && !s.error_active);
    let s = off.controller_state().unwrap();
    assert!(s.error_active && !s.error_passive && !s.restarted);
}

#[test]
fn error_frames_are_refused_on_socketcan_and_socketcand_naming_the_bus() {
    let s = Scenario::shipped(DEFAULT_SCENARIO).unwrap();
    let mut cfg = s.rig_config(&s.name).unwrap();
    let mut f = FaultInjection::new("boff", FaultKind::ErrorFrame, 0.5, 0.7);
    f.error = Some(FaultErrorClass::BusOff);
    let faults = std::slice::from_ref(&f);
    refuse_unsupported("d", &cfg, faults, true).unwrap();
    cfg.bus = BusSection::Socketcan {
        interface: "can0".into(),
    };
    let e = refuse_unsupported("d", &cfg, faults, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"boff\"") && e.contains("error-frame"), "{e}");
    assert!(
        e.contains("socketcan:can0") && e.contains("come from the kernel"),
        "{e}"
    );
    cfg.bus = BusSection::Socketcand {
        host: "rig-pi".into(),
        port: 29536,
        bus: "can0".into(),
    };
    let e = refuse_unsupported("d", &cfg, faults, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("socketcand:rig-pi:29536/can0"), "{e}");
    // A hang needs no bus.
    let mut h = FaultInjection::new("h", FaultKind::Hang, 0.5, 0.7);
    h.service = Some("plant".into());
    refuse_unsupported("d", &cfg, &[h], true).unwrap();
}

#[test]
fn a_refused_trace_names_the_cause() {
    let eperm = std::io::Error::from_raw_os_error(libc::EPERM);
    // A pid that is not traced (this process): the capability and the policy.
    let me = std::process::id() as i32;
    let m = ptrace_error("PTRACE_SEIZE", me, &eperm);
    assert!(
        m.contains("PTRACE_SEIZE") && m.contains("CAP_SYS_PTRACE"),
        "{m}"
    );
    assert!(m.contains("ptrace_scope") || m.contains("no Yama"), "{m}");
    let e = InjectError::Trace {
        fault: "h".into(),
        service: "plant".into(),
        pid: 4242,
        reason: m,
    };
    let text = e.to_string();
    assert!(text.contains("service plant (pid 4242)"), "{text}");
    // No such process.
    let err = Traced::stop_main_thread(i32::MAX).unwrap_err();
    assert!(
        err.contains("PTRACE_SEIZE") && err.contains("no such process"),
        "{err}"
    );
}

/// The child's counters, in memory shared with the test: [main thread, other thread].
struct Counters(*mut AtomicU64);

impl Counters {
    fn new() -> Self {
        // SAFETY: a fresh anonymous shared mapping of two u64 (zeroed by the kernel,
        // suitably aligned), shared with the forked child; never unmapped (test).
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                16,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        assert_ne!(p, libc::MAP_FAILED);
        Self(p.cast())
    }
    fn get(&self, i: usize) -> &AtomicU64 {
        // SAFETY: two AtomicU64 in the live mapping above.
        unsafe { &*self.0.add(i) }
    }
}

static CHILD_STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn child_on_sigterm(_: libc::c_int) {
    CHILD_STOP.store(true, Ordering::SeqCst);
}

extern "C" fn child_other_thread(arg: *mut libc::c_void) -> *mut libc::c_void {
    // SAFETY: `arg` is the second counter of the shared mapping.
    let c = unsafe { &*arg.cast::<AtomicU64>() };
    let ms = libc::timespec {
        tv_sec: 0,
        tv_nsec: 1_000_000,
    };
    loop {
        c.fetch_add(1, Ordering::SeqCst);
        // SAFETY: nanosleep(2) reads `ms`; the remainder pointer may be null.
        unsafe { libc::nanosleep(&ms, std::ptr::null_mut()) };
    }
}

/// The forked child: its main thread (tid = pid) and one other thread count every ms;
/// SIGTERM sets a flag (in whichever thread the kernel picks) that the main thread
/// checks: it exits with code 0 then.
fn child_main(c: &Counters) -> ! {
    let ms = libc::timespec {
        tv_sec: 0,
        tv_nsec: 1_000_000,
    };
    // SAFETY: only async-signal-safe calls or raw system calls after fork(2) in a
    // multi-threaded process (sigaction, pthread_create — glibc resets its stack cache
    // in the child —, nanosleep, _exit); the handler only stores to an atomic.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = child_on_sigterm as extern "C" fn(libc::c_int) as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
        let mut t: libc::pthread_t = std::mem::zeroed();
        if libc::pthread_create(
            &mut t,
            std::ptr::null(),
            child_other_thread,
            c.0.add(1).cast(),
        ) != 0
        {
            libc::_exit(3);
        }
        loop {
            if CHILD_STOP.load(Ordering::SeqCst) {
                libc::_exit(0);
            }
            c.get(0).fetch_add(1, Ordering::SeqCst);
            libc::nanosleep(&ms, std::ptr::null_mut());
        }
    }
}

/// Forks a child that runs [`child_main`] on `c`.
fn fork_child(c: &Counters) -> i32 {
    // SAFETY: fork(2); the child runs only `child_main` (see there) and never returns.
    let pid = unsafe { libc::fork() };
    assert!(pid >= 0, "fork: {}", std::io::Error::last_os_error());
    if pid == 0 {
        child_main(c);
    }
    pid
}

/// Waits until `cond` holds; the bound only keeps a broken test from hanging (it is not
/// a timing assertion).
fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < Duration::from_secs(120), "never: {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Kills and reaps the forked child when the test ends (also on a failed assertion).
struct KillOnDrop(i32);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let mut status = 0;
        // SAFETY: kill(2) and waitpid(2) on our own forked child; if it was reaped
        // already, both fail harmlessly (no other process of ours has its pid yet:
        // the pid is not reused before the reap).
        unsafe {
            if libc::waitpid(self.0, &mut status, libc::WNOHANG | libc::__WALL) == 0 {
                libc::kill(self.0, libc::SIGKILL);
                libc::waitpid(self.0, &mut status, libc::__WALL);
            }
        }
    }
}

/// What `std::process::Child::try_wait` sees: `waitpid(pid, WNOHANG)`.
fn try_wait(pid: i32) -> Option<i32> {
    let mut status = 0;
    // SAFETY: waitpid(2) writes one int into `status`.
    let r = unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
    assert!(r >= 0, "waitpid: {}", std::io::Error::last_os_error());
    (r == pid).then_some(status)
}

/// The state letter of the child's thread `tid` in /proc (`t`: tracing stop).
fn thread_state(pid: i32, tid: i32) -> char {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).unwrap();
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    after.chars().next().unwrap()
}

#[test]
fn a_hang_stops_the_main_thread_only_and_the_child_still_exits_on_sigterm_after_the_detach() {
    let c = Counters::new();
    let pid = fork_child(&c);
    let _reap = KillOnDrop(pid);
    let (main, other) = (c.get(0), c.get(1));
    let n = |a: &AtomicU64| a.load(Ordering::SeqCst);
    wait_until("both threads count", || n(main) > 10 && n(other) > 10);

    // 1. Hang: the main thread stops, the other runs on; the parent's reaping sees
    // nothing (the ptrace-stop was consumed).
    let t = Traced::stop_main_thread(pid).unwrap();
    assert_eq!(try_wait(pid), None, "a hung child is not an exited one");
    assert!(
        t.describe_stop().contains("PTRACE_EVENT_STOP"),
        "{}",
        t.describe_stop()
    );
    assert_eq!(thread_state(pid, pid), 't', "main thread in a tracing stop");
    let m0 = n(main);
    let o0 = n(other);
    wait_until("the other thread counts on", || n(other) > o0 + 200);
    assert_eq!(n(main), m0, "the main thread did not run");
    assert_eq!(try_wait(pid), None, "a hung child is not an exited one");
    // A second tracer is refused, naming the first.
    let again = Traced::stop_main_thread(pid).unwrap_err();
    assert!(again.contains("already traced by pid"), "{again}");
    assert!(t.detach().unwrap(), "detached");
    wait_until("the main thread runs again", || n(main) > m0 + 10);

    // 2. Dropping the hang detaches too.
    let t = Traced::stop_main_thread(pid).unwrap();
    let m1 = n(main);
    let o1 = n(other);
    wait_until("the other thread counts on", || n(other) > o1 + 100);
    assert_eq!(n(main), m1);
    drop(t);
    wait_until("the main thread runs again after the drop", || {
        n(main) > m1 + 10
    });

    // 3. SIGTERM during a hang: the child does not exit while hung, and does after the
    // detach (its main thread saw the flag the handler set).
    let t = Traced::stop_main_thread(pid).unwrap();
    let m2 = n(main);
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let o2 = n(other);
    wait_until("the other thread counts on", || n(other) > o2 + 200);
    assert_eq!(n(main), m2, "hung: the main thread did not run");
    assert_eq!(try_wait(pid), None, "still alive while hung");
    assert!(t.detach().unwrap(), "detached");
    let mut status = None;
    wait_until("the child exits after the detach", || {
        status = try_wait(pid);
        status.is_some()
    });
    let status = status.unwrap();
    assert!(
        libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        "exited by its main thread on the SIGTERM flag, status {status:#x}"
    );
}

#[test]
fn a_hung_child_that_is_killed_has_nothing_to_detach_and_its_exit_stays_its_parents() {
    let c = Counters::new();
    let pid = fork_child(&c);
    let _reap = KillOnDrop(pid);
    wait_until("the main thread counts", || {
        c.get(0).load(Ordering::SeqCst) > 10
    });
    let t = Traced::stop_main_thread(pid).unwrap();
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    wait_until("the child is a zombie", || !alive(pid));
    assert!(!t.detach().unwrap(), "nothing to detach");
    // The exit is still ours to reap (once every thread of it has gone).
    let mut status = None;
    wait_until("the parent reaps the killed child", || {
        status = try_wait(pid);
        status.is_some()
    });
    let status = status.unwrap();
    assert!(
        libc::WIFSIGNALED(status) && libc::WTERMSIG(status) == libc::SIGKILL,
        "{status:#x}"
    );
}

/// `rig inject`'s options as clap parses them.
#[derive(Debug, clap::Parser)]
struct Cli {
    #[command(flatten)]
    args: InjectArgs,
}

fn parse(args: &[&str]) -> Result<InjectArgs, String> {
    use clap::Parser;
    Cli::try_parse_from(std::iter::once("rig-inject").chain(args.iter().copied()))
        .map(|c| c.args)
        .map_err(|e| e.to_string())
}

fn problems(args: &[&str]) -> Vec<String> {
    parse(args).unwrap().problems()
}

#[test]
fn negative_numbers_reach_the_check_which_names_the_option_and_its_range() {
    let cases: [(&[&str], &str); 6] = [
        (
            &["--kind", "drop", "--probability", "1", "--for", "-1"],
            "--for -1 is out of range: expected a positive, finite number of seconds",
        ),
        (
            &["--kind", "drop", "--probability", "1", "--after", "-5"],
            "--after -5 is out of range: expected seconds in [0, 86400]",
        ),
        (
            &["--kind", "babble", "--node", "grip", "--rate", "-5"],
            "--rate -5 is out of range: expected a rate per second in (0, 100000]",
        ),
        (
            &["--kind", "delay", "--delay", "-1"],
            "--delay -1 is out of range: expected seconds in (0, 60]",
        ),
        (
            &["--kind", "drop", "--probability", "-0.5"],
            "--probability -0.5 is out of range: expected a probability in [0, 1]",
        ),
        (
            &["--kind", "drop", "--probability", "1", "--for=-1"],
            "--for -1 is out of range: expected a positive, finite number of seconds",
        ),
    ];
    for (args, want) in cases {
        let p = problems(args);
        assert_eq!(p, vec![want.to_string()], "{args:?}");
    }
    // The options that the parser checks name themselves too.
    let e = parse(&["--kind", "corrupt", "--probability", "1", "--bits", "-1"]).unwrap_err();
    assert!(
        e.contains("--bits") && e.contains("-1 is out of range: expected an integer in [1, 64]"),
        "{e}"
    );
    let e = parse(&["--kind", "drop", "--probability", "1", "--id", "-1"]).unwrap_err();
    assert!(
        e.contains("--id") && e.contains("-1 is out of range"),
        "{e}"
    );
    // Valid options: nothing to say.
    assert!(problems(&["--kind", "drop", "--probability", "1", "--id", "0x183"]).is_empty());
}

#[test]
fn option_problems_are_sentences_that_name_the_options() {
    let p = problems(&["--kind", "drop", "--node", "motor"]);
    assert_eq!(
        p,
        vec![
            "--node is not used by --kind drop (only by --kind silence, babble, bus-off)"
                .to_string(),
            "--kind drop needs --probability (a probability in [0, 1])".to_string(),
        ]
    );
    let p = problems(&["--kind", "pause"]);
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(
        p[0].starts_with("--kind pause needs --service (one of rig-emu, sensors"),
        "{p:?}"
    );
    let p = problems(&["--kind", "stall", "--service", "sensors"]);
    assert_eq!(
        p,
        vec!["--service \"sensors\" is not valid: expected plant (the 1 kHz loop)".to_string()]
    );
    let p = problems(&[
        "--kind",
        "topic-value",
        "--topic",
        "impedance",
        "--field",
        "x",
        "--value",
        "-inf",
        "--frame-id",
        "0x100",
    ]);
    assert!(
        p.contains(
            &"--frame-id is not used by --kind topic-value (only by --kind babble)".to_string()
        ),
        "{p:?}"
    );
    assert!(
        p.iter()
            .any(|l| l
                .starts_with("--field \"x\" is not valid: expected a field of topic impedance")),
        "{p:?}"
    );
    let p = problems(&["--kind", "kill", "--service", "plant", "--name", "Bad Name"]);
    assert_eq!(
        p,
        vec![
            "--name \"Bad Name\" is not valid: expected 1-64 characters of [a-z0-9_-]".to_string()
        ]
    );
    // No message mentions a scenario-file key.
    let all = problems(&[
        "--kind", "delay", "--node", "motor", "--bits", "3", "--for", "0",
    ]);
    assert_eq!(all.len(), 4, "{all:?}");
    for line in &all {
        assert!(!line.contains("faults["), "{line}");
        assert!(!line.contains("_s ") && !line.contains("rate_hz"), "{line}");
    }
}

#[test]
fn can_ids_follow_one_rule_on_id_and_frame_id() {
    for id in ["0x183", "0x7FF", "0x9999", "0x1FFFFFFF"] {
        assert!(
            problems(&["--kind", "drop", "--probability", "1", "--id", id]).is_empty(),
            "--id {id}"
        );
        assert!(
            problems(&[
                "--kind",
                "babble",
                "--node",
                "grip",
                "--rate",
                "10",
                "--frame-id",
                id
            ])
            .is_empty(),
            "--frame-id {id}"
        );
    }
    let rule = "expected a standard id (at most 0x7FF) or an extended id (at most 0x1FFFFFFF)";
    assert_eq!(
        problems(&["--kind", "drop", "--probability", "1", "--id", "0x20000000"]),
        vec![format!("--id 0x20000000 is out of range: {rule}")]
    );
    assert_eq!(
        problems(&[
            "--kind",
            "babble",
            "--node",
            "grip",
            "--rate",
            "10",
            "--frame-id",
            "0x20000000"
        ]),
        vec![format!("--frame-id 0x20000000 is out of range: {rule}")]
    );
    // A babbled id above 0x7FF is an extended frame, up to 0x7FF a standard one.
    let mut f = FaultInjection::new("b", FaultKind::Babble, 0.0, 1.0);
    f.node = Some(FaultNode::Grip);
    f.frame_id = Some(0x9999);
    let frame = babble_frame(&f).unwrap();
    assert!(frame.is_extended() && frame.raw_id() == 0x9999, "{frame:?}");
    f.frame_id = Some(0x7FF);
    let frame = babble_frame(&f).unwrap();
    assert!(!frame.is_extended() && frame.raw_id() == 0x7FF, "{frame:?}");
    f.frame_id = None;
    assert_eq!(babble_frame(&f).unwrap().raw_id(), 0x704);
    f.frame_id = Some(0x2000_0000);
    assert!(babble_frame(&f).is_none());
    // Bus faults match by raw id: an extended id goes to the bus's fault block as is.
    let mut d = FaultInjection::new("d", FaultKind::Drop, 0.0, 1.0);
    d.probability = Some(1.0);
    d.ids = vec![0x9999];
    let c = bus_config(&d, 0, 0);
    assert_eq!(c.target_ids, vec![0x9999]);
    c.validate().unwrap();
}

#[test]
fn faults_that_could_never_take_effect_are_refused_naming_the_fault_and_why() {
    let services = |extra: &[ServiceId]| -> Vec<ServiceId> {
        let mut v = vec![
            ServiceId::Emulator,
            ServiceId::Sensors,
            ServiceId::Plant,
            ServiceId::MotorDriver,
            ServiceId::Modulator,
        ];
        v.extend_from_slice(extra);
        v
    };
    let run = RunInfo {
        duration_s: Some(1.0),
        services: services(&[]),
    };
    let mut late = FaultInjection::new("late", FaultKind::Drop, 5.0, 6.0);
    late.probability = Some(1.0);
    let e = refuse_ineffective(std::slice::from_ref(&late), &run)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("fault \"late\" (kind drop) would never take effect")
            && e.contains("from_s = 5 s, at or after the end of the run (duration 1 s)"),
        "{e}"
    );
    // At the end exactly: never; just before: it does.
    late.from_s = 1.0;
    assert!(refuse_ineffective(std::slice::from_ref(&late), &run).is_err());
    late.from_s = 0.999;
    refuse_ineffective(std::slice::from_ref(&late), &run).unwrap();
    // Without a duration (real time until stopped, rig inject), any start.
    late.from_s = 5.0;
    let open = RunInfo {
        duration_s: None,
        services: services(&[]),
    };
    refuse_ineffective(std::slice::from_ref(&late), &open).unwrap();

    for kind in [FaultKind::Kill, FaultKind::Pause, FaultKind::Hang] {
        let mut f = FaultInjection::new("rec", kind, 0.5, 0.6);
        f.service = Some("recorder".into());
        let e = refuse_ineffective(std::slice::from_ref(&f), &run)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("fault \"rec\" (kind {})", kind.name()))
                && e.contains("service recorder does not run")
                && e.contains("rig up --record DIR"),
            "{e}"
        );
        let recorded = RunInfo {
            duration_s: Some(1.0),
            services: services(&[ServiceId::Recorder]),
        };
        refuse_ineffective(std::slice::from_ref(&f), &recorded).unwrap();
    }
    let mut emu = FaultInjection::new("emu", FaultKind::Pause, 0.5, 0.6);
    emu.service = Some("rig-emu".into());
    let hardware = RunInfo {
        duration_s: None,
        services: vec![ServiceId::Sensors, ServiceId::Plant],
    };
    let e = refuse_ineffective(&[emu], &hardware)
        .unwrap_err()
        .to_string();
    assert!(e.contains("rig-emu does not run with --hardware"), "{e}");
}

#[test]
fn cli_values_parse() {
    assert_eq!(parse_id("0x183"), Ok(0x183));
    assert_eq!(parse_id("387"), Ok(387));
    assert!(parse_id("0xZZ").is_err());
    assert_eq!(parse_kind("topic-value"), Ok(FaultKind::TopicValue));
    assert!(parse_kind("explode").unwrap_err().contains("explode"));
    assert_eq!(parse_node("motor"), Ok(FaultNode::Motor));
    assert_eq!(parse_kind("error-frame"), Ok(FaultKind::ErrorFrame));
    assert_eq!(parse_kind("hang"), Ok(FaultKind::Hang));
    assert_eq!(parse_error_class("bus-off"), Ok(FaultErrorClass::BusOff));
    assert_eq!(
        parse_error_class("error-passive"),
        Ok(FaultErrorClass::ErrorPassive)
    );
    let e = parse_error_class("warning").unwrap_err();
    assert!(e.contains("warning") && e.contains("bus-off"), "{e}");
}
