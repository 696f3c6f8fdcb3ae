//! What `rig inject` and `rig up` refuse, and what `rig inject` does when the rig goes away
//! under it: options named in sentences (negative numbers included), faults that could never
//! take effect refused before `rig up` starts anything, a lock-step rig refused (its frames
//! carry simulated time, `rig inject`'s windows are on CLOCK_MONOTONIC), and a rig that stops
//! during an inject (`rig down`, a killed service) leaves nothing of its domain. Each test
//! runs on its own domain. Timeouts bound a hang only; nothing asserts how fast anything ran.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use iceoryx2::prelude::*;
use rig_tests::{Proc, TestDomain, bin_path, run_rig, shm_files, start_real_time_rig};
use std::process::Command;
use std::time::Duration;

const HANG: Duration = Duration::from_secs(240);
const SHIPPED: &str = include_str!("../../rig-config/scenarios/uncooperative-assistive.toml");

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Nothing of the domain is left: no /dev/shm file, no iceoryx2 root directory. Checked
/// before [`TestDomain::finish`], which would remove what is left before it looks.
fn assert_nothing_left(domain: &TestDomain) {
    let shm = shm_files(domain.name());
    assert!(shm.is_empty(), "left in /dev/shm: {shm:?}");
    let root = rig_core::domain_root(domain.name());
    assert!(!root.exists(), "left: {}", root.display());
}

/// Whether the lock-step request log exists on the domain (as a publish-subscribe service).
fn lockstep_topic_exists(domain: &TestDomain) -> bool {
    let cfg = rig_core::iceoryx2_config(domain.name()).unwrap();
    let name = ServiceName::new(rig_contract::STEP_REQUEST.spec.name).unwrap();
    ipc_threadsafe::Service::does_exist(&name, &cfg, MessagingPattern::PublishSubscribe).unwrap()
}

#[test]
fn rig_inject_names_its_options_in_sentences_and_takes_negative_numbers() {
    let domain = TestDomain::new("inj-opts");
    let d = domain.name();
    let cases: [(&[&str], &str); 7] = [
        (
            &["--kind", "drop", "--probability", "1", "--for", "-1"],
            "rig inject: --for -1 is out of range: expected a positive, finite number of seconds",
        ),
        (
            &["--kind", "drop", "--probability", "1", "--after", "-5"],
            "rig inject: --after -5 is out of range: expected seconds in [0, 86400]",
        ),
        (
            &["--kind", "babble", "--node", "grip", "--rate", "-5"],
            "rig inject: --rate -5 is out of range: expected a rate per second in (0, 100000]",
        ),
        (
            &["--kind", "delay", "--delay", "-1"],
            "rig inject: --delay -1 is out of range: expected seconds in (0, 60]",
        ),
        (
            &["--kind", "drop", "--probability", "1", "--node", "motor"],
            "rig inject: --node is not used by --kind drop (only by --kind silence, babble, bus-off)",
        ),
        (
            &["--kind", "pause"],
            "rig inject: --kind pause needs --service (one of rig-emu, sensors, plant, motor-driver, modulator, recorder)",
        ),
        (
            &["--kind", "drop", "--probability", "1", "--id", "0x20000000"],
            "rig inject: --id 0x20000000 is out of range: expected a standard id (at most 0x7FF) or an extended id (at most 0x1FFFFFFF)",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["inject", "--domain", d];
        all.extend_from_slice(args);
        let out = run_rig(&all);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end(), want, "{args:?}");
        assert!(!err.contains("unexpected argument"), "{err}");
    }
    // An extended id is accepted for the drop as for the babble: here there is no rig.
    let out = run_rig(&[
        "inject",
        "--domain",
        d,
        "--kind",
        "drop",
        "--probability",
        "1",
        "--id",
        "0x9999",
    ]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stdout.contains("0x9999 is above 0x7FF, so it is an extended (29-bit) id"),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("no rig is running on domain {d}")),
        "{stdout}"
    );
    assert_nothing_left(&domain);
    domain.finish();
}

#[test]
fn rig_up_refuses_faults_that_could_never_take_effect_before_anything_starts() {
    let domain = TestDomain::new("up-never");
    let cases = [
        (
            "late",
            "name = \"late\"\nkind = \"drop\"\nprobability = 1.0\nfrom_s = 5.0\nuntil_s = 6.0\n",
            vec![
                "fault \"late\" (kind drop) would never take effect",
                "from_s = 5 s, at or after the end of the run (duration 1 s)",
            ],
        ),
        (
            "kill-rec",
            "name = \"kill-rec\"\nkind = \"kill\"\nservice = \"recorder\"\nfrom_s = 0.5\nuntil_s = 0.6\n",
            vec![
                "fault \"kill-rec\" (kind kill) would never take effect",
                "service recorder does not run",
                "rig up --record DIR",
            ],
        ),
    ];
    for (tag, entry, wants) in cases {
        let path = std::env::temp_dir().join(format!(
            "rig-inject-checks-{}-{tag}.toml",
            std::process::id()
        ));
        std::fs::write(&path, format!("{SHIPPED}\n[[faults]]\n{entry}")).unwrap();
        let out = run_rig(&[
            "up",
            "--domain",
            domain.name(),
            "--scenario",
            path.to_str().unwrap(),
            "--duration",
            "1",
            "--no-socketcand",
            "--status-every",
            "0",
        ]);
        let _ = std::fs::remove_file(&path);
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{tag}");
        for want in wants {
            assert!(err.contains(want), "{tag}: {want:?} not in {err}");
        }
        // Refused before the rig started: no service ran.
        assert!(!text(&out.stdout).contains("rig: running:"), "{tag}");
        assert!(!text(&out.stdout).contains("rig: starting"), "{tag}");
        assert_nothing_left(&domain);
    }
    domain.finish();
}

#[test]
fn rig_inject_refuses_a_lock_step_rig_and_points_to_scenario_faults() {
    let domain = TestDomain::new("inj-lockstep");
    // Lock-step is the shipped default clock.
    let (mut rig, _) = rig_tests::start_lockstep_rig(&domain, "600", &[]);
    let out = run_rig(&[
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "drop",
        "--id",
        "0x183",
        "--probability",
        "1",
        "--for",
        "0.5",
    ]);
    let err = text(&out.stderr);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "the rig on domain {} runs in lock-step",
            domain.name()
        )),
        "{err}"
    );
    assert!(
        err.contains("rig inject applies faults in real time only"),
        "{err}"
    );
    assert!(
        err.contains("[[faults]]") && err.contains("kind = \"drop\""),
        "{err}"
    );
    // Nothing was applied.
    assert!(!stdout.contains("bus faults set"), "{stdout}");
    // The run goes on and stops as usual.
    let status = rig.interrupt(HANG).expect("rig exits on SIGINT");
    let rest = rig.rest_of_stdout();
    print!("{rest}");
    assert!(status.success(), "{status}");
    assert!(rest.contains("stopped by signal"), "{rest}");
    assert_nothing_left(&domain);
    domain.finish();
}

#[test]
fn rig_down_during_rig_inject_ends_the_fault_and_leaves_nothing_of_the_domain() {
    let domain = TestDomain::new("inj-down");
    let (mut rig, _pids) = start_real_time_rig(&domain, &[]);
    // A real-time rig: accepted. 0x7F0 is an id no node sends: the run is not disturbed.
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "drop",
        "--id",
        "0x7F0",
        "--probability",
        "1",
        "--for",
        "100000",
    ]);
    let mut inject = Proc::spawn("rig inject", cmd);
    inject.wait_for_line("bus faults set", HANG);
    // Looking whether the rig runs in lock-step left no lock-step topic behind.
    assert!(!lockstep_topic_exists(&domain));

    let down = run_rig(&["down", "--domain", domain.name()]);
    let said = text(&down.stdout);
    assert!(down.status.success(), "{said}");
    assert!(said.contains("stopped"), "{said}");
    // `rig down` did not have to signal rig inject: it went by itself.
    assert!(!said.contains("still alive after"), "{said}");
    assert!(!said.contains("SIGTERM to rig-inject"), "{said}");
    let status = rig.wait(HANG).expect("the rig stops on rig down");
    print!("{}", rig.rest_of_stdout());
    assert!(status.success(), "{status}");
    let status = inject
        .wait(HANG)
        .expect("rig inject ends by itself when the rig stops");
    let out = inject.rest_of_stdout();
    print!("{out}");
    assert!(status.success(), "{status}");
    assert!(
        out.contains(&format!(
            "the rig on domain {} stopped at t = ",
            domain.name()
        )),
        "{out}"
    );
    assert!(out.contains("its supervisor (node rig, pid"), "{out}");
    assert!(out.contains("The fault was ended early."), "{out}");
    assert!(!out.contains("interrupted"), "{out}");
    assert_nothing_left(&domain);
    domain.finish();
}

#[test]
fn a_rig_that_stops_on_an_injected_kill_leaves_nothing_of_the_domain() {
    let domain = TestDomain::new("inj-kill");
    let (mut rig, pids) = start_real_time_rig(&domain, &[]);
    let modulator = pids.iter().find(|(n, _)| n == "modulator").unwrap().1;
    let mut cmd = Command::new(bin_path("rig"));
    cmd.args([
        "inject",
        "--domain",
        domain.name(),
        "--kind",
        "kill",
        "--service",
        "modulator",
        "--for",
        "100000",
    ]);
    let mut inject = Proc::spawn("rig inject", cmd);
    inject.wait_for_line(&format!("SIGKILL to modulator (pid {modulator})"), HANG);
    let status = rig.wait(HANG).expect("the rig stops when a service dies");
    let rest = rig.rest_of_stdout();
    print!("{rest}");
    assert!(!status.success(), "a killed service fails the run");
    assert!(rest.contains("service modulator died"), "{rest}");
    let status = inject
        .wait(HANG)
        .expect("rig inject ends by itself when the rig stops");
    let out = inject.rest_of_stdout();
    print!("{out}");
    assert!(status.success(), "{status}");
    assert!(out.contains("stopped at t = "), "{out}");
    assert!(out.contains("The kill had been done."), "{out}");
    assert_nothing_left(&domain);
    domain.finish();
}
