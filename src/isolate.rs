//! Parsing an uploaded Excel workbook in a child process (service layer).
//!
//! Why: the `.xls` reader (calamine, [`crate::formats::footscan_xls`]) has
//! open reports of panics and of allocations sized by a malformed file's
//! header fields. A panic is caught in-process, but a multi-gigabyte
//! allocation aborts the process: the server and its workers with it. So
//! the API hands a workbook to `podokin read-pressure-isolated` (this
//! binary, a hidden subcommand) with an address-space limit of
//! [`CHILD_MEMORY_BYTES`], a CPU limit of [`CHILD_CPU_SECONDS`] and a wall
//! timeout of [`CHILD_WALL_TIMEOUT`]. The child writes the bytes to store (a
//! footscan APD written from the parsed recording) on stdout and exits 0,
//! or writes the [`ParseError`] as JSON and exits [`EXIT_PARSE_ERROR`]; any
//! other end (killed by a limit, crashed) is a parse error of the file as a
//! whole. The parent reads the stored APD back, which is what the jobs
//! read later too.

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::formats::{ParseError, PressureUpload};
use crate::recording::PressureFormat;

/// Address-space limit of the child, bytes (our choice: the sample
/// workbook needs ~30 MB; a 64 MB workbook of numbers a few hundred MB).
pub const CHILD_MEMORY_BYTES: u64 = 2 * 1024 * 1024 * 1024;
/// CPU limit of the child, s (our choice: the sample reads in 0.1 s).
pub const CHILD_CPU_SECONDS: u64 = 30;
/// Wall-clock limit on the child, after which it is killed.
pub const CHILD_WALL_TIMEOUT: Duration = Duration::from_secs(60);
/// The child's exit code for a file that does not parse.
pub const EXIT_PARSE_ERROR: i32 = 3;

/// The child's side: reads the workbook from stdin, writes the result
/// (module docs). Returns the exit code.
pub fn child_main() -> i32 {
    let mut bytes = Vec::new();
    let limit = crate::formats::footscan_xls::MAX_WORKBOOK_BYTES as u64 + 1;
    if std::io::stdin().take(limit).read_to_end(&mut bytes).is_err() {
        return 2;
    }
    let mut out = std::io::stdout().lock();
    match crate::formats::footscan_xls::read_footscan_xls(&bytes) {
        Ok(up) => {
            if out.write_all(&up.stored_bytes).is_err() {
                return 2;
            }
            0
        }
        Err(e) => {
            let _ = out.write_all(serde_json::to_string(&e).unwrap_or_default().as_bytes());
            EXIT_PARSE_ERROR
        }
    }
}

/// The parent's side: the workbook parsed by `exe read-pressure-isolated`.
pub fn read_xls_isolated(bytes: &[u8], exe: &Path) -> Result<PressureUpload, ParseError> {
    let stopped = |why: &str| {
        tracing::warn!(reason = why, "isolated workbook reader stopped");
        ParseError::file("the Excel reader stopped on this workbook (a malformed .xls); expected footscan's Dynamic Roll off export")
    };
    let mut cmd = Command::new(exe);
    cmd.arg("read-pressure-isolated")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    limit_child(&mut cmd);
    let mut child = cmd.spawn().map_err(|e| {
        tracing::error!(error = %e, exe = %exe.display(), "cannot start the isolated workbook reader");
        ParseError::file("the workbook could not be read here; try again later")
    })?;
    let stdin = child.stdin.take();
    let stdout = child.stdout.take();
    // Feed and drain on threads (either pipe can fill); scoped, so the
    // writer borrows the upload instead of copying it. A killed child closes
    // both pipes, so the threads end and the scope's join returns.
    let (status, out) = std::thread::scope(|scope| {
        scope.spawn(move || {
            if let Some(mut s) = stdin {
                let _ = s.write_all(bytes);
            }
        });
        let reader = scope.spawn(move || {
            let mut out = Vec::new();
            if let Some(s) = stdout {
                let _ = s.take(256 * 1024 * 1024).read_to_end(&mut out);
            }
            out
        });
        let status = wait_for(&mut child);
        (status, reader.join().unwrap_or_default())
    });
    let status = status.map_err(stopped)?;
    match status.code() {
        Some(0) => {
            let mut up = crate::formats::read_pressure(&out, None).map_err(|_| stopped("child output unreadable"))?;
            up.recording.format = PressureFormat::FootscanXls;
            up.removed_fields = crate::formats::footscan_xls::REMOVED_FIELDS.map(String::from).to_vec();
            Ok(up)
        }
        Some(EXIT_PARSE_ERROR) => Err(serde_json::from_slice(&out).map_err(|_| stopped("child error unreadable"))?),
        _ => Err(stopped("killed or crashed")),
    }
}

/// The child's exit status, killing it after [`CHILD_WALL_TIMEOUT`]; the
/// reason when it had to be stopped or could not be waited for.
fn wait_for(child: &mut std::process::Child) -> Result<std::process::ExitStatus, &'static str> {
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(s)) => return Ok(s),
            Ok(None) if start.elapsed() > CHILD_WALL_TIMEOUT => {
                let _ = child.kill();
                let _ = child.wait();
                return Err("wall timeout");
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(5)),
            Err(_) => return Err("wait failed"),
        }
    }
}

/// Address-space and CPU limits on the child (Linux `setrlimit` between
/// fork and exec).
fn limit_child(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs in the forked child before exec and calls
    // only setrlimit, which is async-signal-safe; it allocates nothing.
    unsafe {
        cmd.pre_exec(|| {
            let mem = libc::rlimit { rlim_cur: CHILD_MEMORY_BYTES, rlim_max: CHILD_MEMORY_BYTES };
            let cpu = libc::rlimit { rlim_cur: CHILD_CPU_SECONDS, rlim_max: CHILD_CPU_SECONDS };
            if libc::setrlimit(libc::RLIMIT_AS, &mem) != 0 || libc::setrlimit(libc::RLIMIT_CPU, &cpu) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}
