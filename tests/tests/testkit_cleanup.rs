//! The test kit's guards clean up after a test that panics: `TestDomain` removes the
//! domain's /dev/shm files and its iceoryx2 root under /tmp/iceoryx2 when it is dropped while
//! the test unwinds, and `Proc` kills the process with every process it started first (also
//! a service that is stopped, which the supervisor's parent-death SIGTERM cannot end). Each
//! test panics on purpose inside `catch_unwind` and then looks for what is left.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_contract::ipc::{Domain, Reader, Writer};
use rig_contract::{SERVICE_STATUS, ServiceStatus};
use rig_tests::{Proc, TestDomain, shm_files, start_real_time_rig};
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

/// Everything of `domain` that is left: /dev/shm files and the iceoryx2 root's entries.
fn left_of(domain: &str) -> (Vec<String>, Vec<String>) {
    let root = rig_core::domain_root(domain);
    let mut in_root = Vec::new();
    collect(&root, &mut in_root);
    if root.exists() {
        in_root.push(root.display().to_string());
    }
    (shm_files(domain), in_root)
}

fn collect(dir: &Path, out: &mut Vec<String>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.filter_map(Result::ok) {
        collect(&e.path(), out);
        out.push(e.path().display().to_string());
    }
}

/// `true` while `pid` is a process that has not exited (a zombie has).
fn runs(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.get(s.rfind(')')? + 2..)?.chars().next())
        .is_some_and(|state| state != 'Z' && state != 'X')
}

#[test]
fn a_test_domain_dropped_by_a_panic_leaves_nothing_in_dev_shm_and_tmp_iceoryx2() {
    let name = Mutex::new(String::new());
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
        let domain = TestDomain::new("panic-files");
        *name.lock().unwrap() = domain.name().to_string();
        let ipc = Domain::open(domain.name(), "panic-test").unwrap();
        let mut writer: Writer<ServiceStatus> = ipc.writer(SERVICE_STATUS).unwrap();
        let _reader: Reader<ServiceStatus> = ipc.reader(SERVICE_STATUS).unwrap();
        writer.publish(ServiceStatus::default()).unwrap();
        // The resources exist: the test below would fail without a cleanup.
        let (shm, root) = left_of(domain.name());
        assert!(!shm.is_empty() && !root.is_empty(), "{shm:?} {root:?}");
        panic!("on purpose, with the domain's resources open");
    }));
    assert!(result.is_err(), "the closure panicked");
    let name = name.into_inner().unwrap();
    assert!(!name.is_empty());
    let (shm, root) = left_of(&name);
    assert!(shm.is_empty(), "left in /dev/shm: {shm:?}");
    assert!(root.is_empty(), "left under the iceoryx2 root: {root:?}");
}

#[test]
fn a_panic_beside_a_running_rig_kills_its_processes_even_a_stopped_one_and_leaves_no_files() {
    let seen: Mutex<(String, Vec<(String, i32)>)> = Mutex::new((String::new(), Vec::new()));
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
        let domain = TestDomain::new("panic-rig");
        let (_rig, pids) = start_real_time_rig(&domain, &[]);
        assert_eq!(pids.len(), 5, "{pids:?}");
        *seen.lock().unwrap() = (domain.name().to_string(), pids.clone());
        // A reader of the test's own on the domain, and the plant stopped (SIGSTOP, as
        // `rig inject --kind pause` does): it must be gone too before the files go.
        let ipc = Domain::open(domain.name(), "panic-test").unwrap();
        let _beats: Reader<ServiceStatus> = ipc.reader(SERVICE_STATUS).unwrap();
        let plant = pids.iter().find(|(n, _)| n == "plant").unwrap().1;
        // SAFETY: kill(2) on a service of this test's own rig.
        unsafe { libc::kill(plant, libc::SIGSTOP) };
        let (shm, root) = left_of(domain.name());
        assert!(!shm.is_empty() && !root.is_empty(), "{shm:?} {root:?}");
        panic!("on purpose, while the rig runs");
    }));
    assert!(result.is_err(), "the closure panicked");
    let (name, pids) = seen.into_inner().unwrap();
    assert!(!name.is_empty() && !pids.is_empty());
    // The domain's drop waited for the processes to be gone before it removed the files,
    // so nothing of the rig runs any more (a zombie's reaping by init is not waited for
    // here: it cannot hold a file).
    let still: Vec<_> = pids.iter().filter(|(_, p)| runs(*p)).collect();
    assert!(still.is_empty(), "still running: {still:?}");
    let (shm, root) = left_of(&name);
    assert!(shm.is_empty(), "left in /dev/shm: {shm:?}");
    assert!(root.is_empty(), "left under the iceoryx2 root: {root:?}");
}

#[test]
fn a_proc_dropped_by_a_panic_kills_the_processes_its_process_started() {
    // A shell that starts a `sleep` and waits for it: the sleep has no parent-death signal,
    // so killing the shell alone would leave it running.
    let mut grandchild = 0;
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "sleep 1000 & echo \"started $!\"; wait"]);
        let mut p = Proc::spawn("sh", cmd);
        let line = p.wait_for_line("started ", Duration::from_secs(60));
        grandchild = line.trim().trim_start_matches("started ").parse().unwrap();
        assert!(runs(grandchild), "the sleep runs");
        panic!("on purpose, with the shell and its sleep running");
    }));
    assert!(result.is_err(), "the closure panicked");
    assert!(grandchild > 0);
    let left = runs(grandchild);
    if left {
        // SAFETY: kill(2) on the sleep this test started (it still runs, so its pid is its).
        unsafe { libc::kill(grandchild, libc::SIGKILL) };
    }
    assert!(
        !left,
        "the shell's sleep (pid {grandchild}) outlived the dropped Proc"
    );
}
