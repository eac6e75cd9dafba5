//! What the load clients (benches/assess_load.rs, benches/stream_load.rs,
//! benches/slowloris_load.rs) share, included by its path: the client's own CPU time, and a
//! pacing thread's timer slack.

/// The client's own CPU time so far (user + system, getrusage), s.
pub fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes into the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: RUSAGE_SELF and a valid pointer.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// Give the calling thread 1 µs of timer slack (PR_SET_TIMERSLACK; the default is 50 µs), so
/// that its `thread::sleep` to a deadline wakes within microseconds of it.
#[allow(dead_code)]
pub fn tight_timer_slack() {
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes an integer and changes this thread only.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
}
