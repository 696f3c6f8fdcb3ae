//! The bus itself: one broadcast ring per bus in a POSIX shared-memory segment.
//!
//! Layout: a fixed header (magic, capacity, a writer lock, the head sequence number, a
//! participant table, the bus-wide fault block) followed by `capacity` slots of 64 bytes.
//! Writers serialise on a tiny spin lock (held for a handful of stores, never across a system
//! call), take the next sequence number and publish the frame into slot `seq % capacity`
//! under a per-slot sequence lock. Readers never write to the ring: each keeps its own
//! cursor, copies a slot and validates it with the slot's version word, so a reader can never
//! block a writer, and a reader that falls more than `capacity` frames behind learns exactly
//! how many frames it lost from the sequence numbers.
//!
//! Everything in the mapping is accessed through atomics only.

use std::ffi::CString;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering, fence};
use std::time::{Duration, Instant};

use super::wire::{WIRE_WORDS, WireFrame};

const MAGIC: u64 = 0x5249_4756_4255_5331; // "RIGVBUS1"
const LAYOUT_VERSION: u64 = 1;
/// Participants (endpoints and fault controllers) one bus can hold.
pub const MAX_PARTICIPANTS: usize = 64;
/// Words of the bus-wide fault block.
pub(crate) const FAULT_WORDS: usize = 64;
const HEADER_BYTES: usize = 8192;
const SLOT_BYTES: usize = 64;
const NAME_WORDS: usize = 4;

#[repr(C)]
struct Participant {
    /// Owning process id, 0 = free.
    pid: AtomicU64,
    /// Endpoint id.
    id: AtomicU64,
    /// 1 = endpoint, 2 = fault controller.
    role: AtomicU64,
    /// Node name, up to 32 bytes, zero padded.
    name: [AtomicU64; NAME_WORDS],
}

#[repr(C)]
struct Header {
    magic: AtomicU64,
    layout: AtomicU64,
    capacity: AtomicU64,
    lock: AtomicU64,
    head: AtomicU64,
    next_endpoint_id: AtomicU64,
    sleepers: AtomicU64,
    closed: AtomicU64,
    fault_version: AtomicU64,
    fault: [AtomicU64; FAULT_WORDS],
    participants: [Participant; MAX_PARTICIPANTS],
}

const _: () = assert!(std::mem::size_of::<Header>() <= HEADER_BYTES);

#[repr(C, align(64))]
struct Slot {
    version: AtomicU64,
    words: [AtomicU64; WIRE_WORDS],
}

const _: () = assert!(std::mem::size_of::<Slot>() == SLOT_BYTES);

/// What went wrong with the ring (the caller adds domain and bus).
#[derive(Debug)]
pub(crate) enum RingError {
    Os(&'static str, std::io::Error),
    Incompatible(String),
    Full,
    Timeout(&'static str),
}

impl std::fmt::Display for RingError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RingError::Os(what, e) => write!(f, "{what}: {e}"),
            RingError::Incompatible(s) => write!(f, "incompatible bus segment: {s}"),
            RingError::Full => write!(f, "all {MAX_PARTICIPANTS} participant slots are taken"),
            RingError::Timeout(what) => write!(f, "timed out while {what}"),
        }
    }
}

impl std::error::Error for RingError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            RingError::Os(_, e) => Some(e),
            _ => None,
        }
    }
}

/// Role of a participant in the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Endpoint = 1,
    Controller = 2,
}

/// One entry of the participant table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ParticipantInfo {
    pub pid: u32,
    pub id: u64,
    pub role: u64,
    pub name: String,
}

/// Result of reading at a cursor.
pub(crate) enum Read {
    /// Nothing new.
    Empty,
    /// Frames `[cursor, resume)` were overwritten before we read them.
    Lost { resume: u64 },
    /// The frame at the cursor.
    Frame(WireFrame),
}

fn total_len(capacity: u64) -> Option<usize> {
    usize::try_from(capacity)
        .ok()?
        .checked_mul(SLOT_BYTES)?
        .checked_add(HEADER_BYTES)
}

fn errno() -> std::io::Error {
    std::io::Error::last_os_error()
}

/// `true` unless the process certainly does not exist (a zombie counts as alive).
pub(crate) fn pid_alive(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if p <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(p, 0) };
    r == 0 || errno().raw_os_error() != Some(libc::ESRCH)
}

struct Mapping {
    base: NonNull<u8>,
    len: usize,
}

impl Mapping {
    fn map(fd: libc::c_int, len: usize) -> Result<Self, RingError> {
        // SAFETY: a fresh shared mapping of a file descriptor we own; the result is checked.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(RingError::Os("mmap", errno()));
        }
        let base = NonNull::new(p.cast::<u8>()).ok_or(RingError::Os("mmap", errno()))?;
        Ok(Self { base, len })
    }

    fn header(&self) -> &Header {
        // SAFETY: the mapping is at least HEADER_BYTES long, page aligned, and Header consists
        // of atomics only, for which any bit pattern is valid.
        unsafe { &*self.base.as_ptr().cast::<Header>() }
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: unmapping exactly what `map` mapped; no references outlive `self`.
        unsafe { libc::munmap(self.base.as_ptr().cast(), self.len) };
    }
}

struct Fd(libc::c_int);
impl Drop for Fd {
    fn drop(&mut self) {
        // SAFETY: closing a descriptor we own.
        unsafe { libc::close(self.0) };
    }
}

/// An attachment to one bus segment.
pub(crate) struct Ring {
    map: Mapping,
    capacity: u64,
    shm_name: CString,
    /// Index in the participant table, if registered.
    slot: Option<usize>,
    pid: u32,
    id: u64,
}

// SAFETY: all shared state is reached through atomics; the mapping is owned by the Ring.
unsafe impl Send for Ring {}
// SAFETY: as above; no interior non-atomic mutation.
unsafe impl Sync for Ring {}

/// Holds the writer lock.
pub(crate) struct LockGuard<'a> {
    lock: &'a AtomicU64,
}

impl Drop for LockGuard<'_> {
    fn drop(&mut self) {
        self.lock.store(0, Ordering::Release);
    }
}

impl Ring {
    /// Opens (creating if needed) the segment `shm_name` and registers as a participant.
    pub(crate) fn attach(
        shm_name: &str,
        capacity: u64,
        role: Role,
        name: &str,
        timeout: Duration,
    ) -> Result<Self, RingError> {
        let start = Instant::now();
        loop {
            if let Some(mut ring) = Self::open_segment(shm_name, capacity, true, timeout)? {
                match ring.register(role, name) {
                    Ok(true) => return Ok(ring),
                    Ok(false) => {} // segment is being removed: retry with a fresh one
                    Err(e) => return Err(e),
                }
            }
            if start.elapsed() > timeout {
                return Err(RingError::Timeout("opening the bus segment"));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Opens an existing segment without registering (for cleanup); `None` if there is none.
    pub(crate) fn open_existing(shm_name: &str) -> Result<Option<Self>, RingError> {
        Self::open_segment(shm_name, 0, false, Duration::from_secs(1))
    }

    fn open_segment(
        shm_name: &str,
        capacity: u64,
        create: bool,
        timeout: Duration,
    ) -> Result<Option<Self>, RingError> {
        let cname = CString::new(format!("/{shm_name}"))
            .map_err(|_| RingError::Incompatible("name contains NUL".into()))?;
        let pid = std::process::id();
        if create {
            let len = total_len(capacity)
                .ok_or_else(|| RingError::Incompatible(format!("capacity {capacity}")))?;
            // SAFETY: valid NUL-terminated name; the result is checked.
            let fd = unsafe {
                libc::shm_open(
                    cname.as_ptr(),
                    libc::O_RDWR | libc::O_CREAT | libc::O_EXCL | libc::O_CLOEXEC,
                    0o600 as libc::mode_t,
                )
            };
            if fd >= 0 {
                let fd = Fd(fd);
                // SAFETY: resizing a descriptor we own.
                if unsafe { libc::ftruncate(fd.0, len as libc::off_t) } != 0 {
                    let e = errno();
                    // SAFETY: removing the half-made segment we just created.
                    unsafe { libc::shm_unlink(cname.as_ptr()) };
                    return Err(RingError::Os("ftruncate", e));
                }
                let map = Mapping::map(fd.0, len)?;
                let h = map.header();
                h.layout.store(LAYOUT_VERSION, Ordering::Relaxed);
                h.capacity.store(capacity, Ordering::Relaxed);
                h.next_endpoint_id.store(1, Ordering::Relaxed);
                h.magic.store(MAGIC, Ordering::Release);
                return Ok(Some(Self {
                    map,
                    capacity,
                    shm_name: cname,
                    slot: None,
                    pid,
                    id: 0,
                }));
            }
            let e = errno();
            if e.raw_os_error() != Some(libc::EEXIST) {
                return Err(RingError::Os("shm_open(create)", e));
            }
        }
        // SAFETY: valid NUL-terminated name; the result is checked.
        let fd = unsafe { libc::shm_open(cname.as_ptr(), libc::O_RDWR | libc::O_CLOEXEC, 0) };
        if fd < 0 {
            let e = errno();
            if e.raw_os_error() == Some(libc::ENOENT) {
                return Ok(None);
            }
            return Err(RingError::Os("shm_open", e));
        }
        let fd = Fd(fd);
        let start = Instant::now();
        // Wait until the creator has sized and initialised the segment.
        let (size, cap) = loop {
            // SAFETY: fstat into a zeroed, writable stat struct.
            let mut st: libc::stat = unsafe { std::mem::zeroed() };
            // SAFETY: as above, descriptor is open.
            if unsafe { libc::fstat(fd.0, &mut st) } != 0 {
                return Err(RingError::Os("fstat", errno()));
            }
            let size = usize::try_from(st.st_size).unwrap_or(0);
            if size >= HEADER_BYTES {
                let head = Mapping::map(fd.0, HEADER_BYTES)?;
                let h = head.header();
                if h.magic.load(Ordering::Acquire) == MAGIC {
                    let layout = h.layout.load(Ordering::Relaxed);
                    if layout != LAYOUT_VERSION {
                        return Err(RingError::Incompatible(format!(
                            "layout {layout}, this build speaks {LAYOUT_VERSION}"
                        )));
                    }
                    break (size, h.capacity.load(Ordering::Relaxed));
                }
            }
            if start.elapsed() > timeout {
                if !create {
                    return Ok(None);
                }
                return Err(RingError::Timeout("waiting for the bus creator"));
            }
            std::thread::sleep(Duration::from_micros(100));
        };
        if total_len(cap) != Some(size) {
            return Err(RingError::Incompatible(format!(
                "segment of {size} bytes does not match capacity {cap}"
            )));
        }
        let map = Mapping::map(fd.0, size)?;
        Ok(Some(Self {
            map,
            capacity: cap,
            shm_name: cname,
            slot: None,
            pid,
            id: 0,
        }))
    }

    fn h(&self) -> &Header {
        self.map.header()
    }

    fn slot_at(&self, seq: u64) -> &Slot {
        let idx = (seq % self.capacity) as usize;
        // SAFETY: idx < capacity, the mapping holds HEADER_BYTES + capacity * SLOT_BYTES bytes,
        // the slot area is 64-byte aligned (page-aligned base + 8192) and Slot is atomics only.
        unsafe {
            &*self
                .map
                .base
                .as_ptr()
                .add(HEADER_BYTES + idx * SLOT_BYTES)
                .cast::<Slot>()
        }
    }

    /// Ring depth in frames.
    pub(crate) fn capacity(&self) -> u64 {
        self.capacity
    }

    /// This participant's endpoint id (0 if not registered).
    pub(crate) fn id(&self) -> u64 {
        self.id
    }

    /// Takes the writer lock. A holder that died is detected by its pid and the lock taken over.
    pub(crate) fn lock(&self) -> LockGuard<'_> {
        let lock = &self.h().lock;
        let me = (u64::from(self.pid) << 32) | 1;
        let mut spins: u32 = 0;
        loop {
            match lock.compare_exchange_weak(0, me, Ordering::Acquire, Ordering::Relaxed) {
                Ok(_) => return LockGuard { lock },
                Err(cur) => {
                    spins = spins.wrapping_add(1);
                    if spins < 64 {
                        std::hint::spin_loop();
                    } else if spins < 256 {
                        std::thread::yield_now();
                    } else {
                        std::thread::sleep(Duration::from_micros(20));
                        if spins.is_multiple_of(256) && cur != 0 && !pid_alive((cur >> 32) as u32) {
                            // The holder died inside the critical section. Its slot write (if
                            // any) was never committed to `head`, so taking over is safe.
                            if lock
                                .compare_exchange(cur, me, Ordering::Acquire, Ordering::Relaxed)
                                .is_ok()
                            {
                                return LockGuard { lock };
                            }
                        }
                    }
                }
            }
        }
    }

    /// Removes entries of dead processes; returns how many live entries remain. Lock held.
    fn purge_dead(&self, _g: &LockGuard<'_>) -> usize {
        let mut live = 0;
        for p in &self.h().participants {
            let pid = p.pid.load(Ordering::Relaxed);
            if pid == 0 {
                continue;
            }
            if pid_alive(pid as u32) {
                live += 1;
            } else {
                p.pid.store(0, Ordering::Relaxed);
            }
        }
        live
    }

    /// Registers; `Ok(false)` if the segment is being removed.
    fn register(&mut self, role: Role, name: &str) -> Result<bool, RingError> {
        let g = self.lock();
        let h = self.h();
        if h.closed.load(Ordering::Relaxed) != 0 {
            return Ok(false);
        }
        self.purge_dead(&g);
        let Some(idx) = h
            .participants
            .iter()
            .position(|p| p.pid.load(Ordering::Relaxed) == 0)
        else {
            return Err(RingError::Full);
        };
        let id = h.next_endpoint_id.fetch_add(1, Ordering::Relaxed);
        let p = &h.participants[idx];
        p.id.store(id, Ordering::Relaxed);
        p.role.store(role as u64, Ordering::Relaxed);
        let mut bytes = [0u8; NAME_WORDS * 8];
        let n = name.len().min(bytes.len());
        bytes[..n].copy_from_slice(&name.as_bytes()[..n]);
        for (i, w) in p.name.iter().enumerate() {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[i * 8..i * 8 + 8]);
            w.store(u64::from_le_bytes(b), Ordering::Relaxed);
        }
        p.pid.store(u64::from(self.pid), Ordering::Relaxed);
        drop(g);
        self.slot = Some(idx);
        self.id = id;
        Ok(true)
    }

    /// Snapshot of the participant table.
    pub(crate) fn participants(&self) -> Vec<ParticipantInfo> {
        let _g = self.lock();
        self.h()
            .participants
            .iter()
            .filter(|p| p.pid.load(Ordering::Relaxed) != 0)
            .map(|p| {
                let mut bytes = Vec::with_capacity(NAME_WORDS * 8);
                for w in &p.name {
                    bytes.extend_from_slice(&w.load(Ordering::Relaxed).to_le_bytes());
                }
                let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                ParticipantInfo {
                    pid: p.pid.load(Ordering::Relaxed) as u32,
                    id: p.id.load(Ordering::Relaxed),
                    role: p.role.load(Ordering::Relaxed),
                    name: String::from_utf8_lossy(&bytes[..end]).into_owned(),
                }
            })
            .collect()
    }

    /// If no live participant remains, marks the segment closed and unlinks it.
    /// Returns `true` if it was removed.
    pub(crate) fn remove_if_unused(&self) -> bool {
        let g = self.lock();
        let h = self.h();
        if h.closed.load(Ordering::Relaxed) != 0 {
            return false;
        }
        if self.purge_dead(&g) > 0 {
            return false;
        }
        h.closed.store(1, Ordering::Relaxed);
        // SAFETY: valid NUL-terminated name.
        unsafe { libc::shm_unlink(self.shm_name.as_ptr()) };
        true
    }

    /// Publishes a frame; fills in `bus_seq`; returns the sequence number.
    pub(crate) fn publish(&self, wire: &mut WireFrame) -> u64 {
        let g = self.lock();
        let h = self.h();
        let seq = h.head.load(Ordering::Relaxed);
        wire.bus_seq = seq;
        let slot = self.slot_at(seq);
        slot.version.store(2 * seq + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, v) in slot.words.iter().zip(wire.to_words()) {
            w.store(v, Ordering::Relaxed);
        }
        slot.version.store(2 * seq + 2, Ordering::Release);
        h.head.store(seq + 1, Ordering::SeqCst);
        drop(g);
        seq
    }

    /// Next sequence number to be published.
    pub(crate) fn head(&self) -> u64 {
        self.h().head.load(Ordering::SeqCst)
    }

    /// `true` if some reader is (about to be) asleep and wants a notification.
    pub(crate) fn has_sleepers(&self) -> bool {
        self.h().sleepers.load(Ordering::SeqCst) != 0
    }

    /// Announces (+1) or withdraws (-1) a sleeping reader.
    pub(crate) fn sleeper(&self, enter: bool) {
        let s = &self.h().sleepers;
        if enter {
            s.fetch_add(1, Ordering::SeqCst);
        } else {
            // Never wrap below zero (a crashed reader may have left a count behind).
            let _ = s.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| v.checked_sub(1));
        }
    }

    /// Reads the frame at `cursor`.
    pub(crate) fn read(&self, cursor: u64) -> Read {
        let head = self.head();
        if cursor >= head {
            return Read::Empty;
        }
        let lost_resume = |head: u64| Read::Lost {
            resume: (cursor + 1).max(head.saturating_sub(self.capacity)),
        };
        if head - cursor > self.capacity {
            return Read::Lost {
                resume: head - self.capacity,
            };
        }
        let slot = self.slot_at(cursor);
        let v1 = slot.version.load(Ordering::Acquire);
        if v1 != 2 * cursor + 2 {
            return lost_resume(self.head());
        }
        let mut words = [0u64; WIRE_WORDS];
        for (d, w) in words.iter_mut().zip(&slot.words) {
            *d = w.load(Ordering::Relaxed);
        }
        fence(Ordering::Acquire);
        if slot.version.load(Ordering::Relaxed) != v1 {
            return lost_resume(self.head());
        }
        Read::Frame(WireFrame::from_words(words))
    }

    /// Version of the bus-wide fault block (changes on every update).
    pub(crate) fn fault_version(&self) -> u64 {
        self.h().fault_version.load(Ordering::Acquire)
    }

    /// Consistent copy of the fault block, with its version.
    /// `None` if a writer is mid-update for too long (it died: keep the previous copy).
    pub(crate) fn read_faults(&self) -> Option<(u64, [u64; FAULT_WORDS])> {
        let h = self.h();
        for _ in 0..10_000 {
            let v1 = h.fault_version.load(Ordering::Acquire);
            if v1 % 2 == 1 {
                std::thread::yield_now();
                continue;
            }
            let mut words = [0u64; FAULT_WORDS];
            for (d, w) in words.iter_mut().zip(&h.fault) {
                *d = w.load(Ordering::Relaxed);
            }
            fence(Ordering::Acquire);
            if h.fault_version.load(Ordering::Relaxed) == v1 {
                return Some((v1, words));
            }
        }
        None
    }

    /// Replaces the fault block.
    pub(crate) fn write_faults(&self, words: &[u64; FAULT_WORDS]) {
        let _g = self.lock();
        let h = self.h();
        let v = h.fault_version.load(Ordering::Relaxed);
        // An odd value left by a writer that died mid-update is repaired here.
        let base = v | 1;
        h.fault_version.store(base, Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, v) in h.fault.iter().zip(words) {
            w.store(*v, Ordering::Relaxed);
        }
        h.fault_version.store(base + 1, Ordering::Release);
    }
}

impl Drop for Ring {
    fn drop(&mut self) {
        if let Some(idx) = self.slot.take() {
            {
                let _g = self.lock();
                self.h().participants[idx].pid.store(0, Ordering::Relaxed);
            }
            self.remove_if_unused();
        }
    }
}
