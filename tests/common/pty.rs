//! Running the real `pact` console on a pseudo-terminal of its own, as in a terminal
//! emulator: the pty pair, a thread draining what the console draws, the screen replayed onto
//! a grid (cursor moves and printed text; colours skipped) and a wait with the screen in the
//! failure message.

use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A pseudo-terminal for the child: the master stays here, the slave becomes its terminal.
pub fn open_terminal(cols: u16, rows: u16) -> (OwnedFd, OwnedFd) {
    let mut master: libc::c_int = -1;
    let mut slave: libc::c_int = -1;
    let ws = libc::winsize {
        ws_row: rows,
        ws_col: cols,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two fds into the ints; name and termios are null, ws is valid.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            &ws,
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both fds were just returned by openpty and are owned by nobody else.
    unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) }
}

/// Everything the console wrote, kept by a thread that drains the master side (a full pty
/// would block the child's writes).
pub fn drain(master: std::fs::File) -> Arc<Mutex<Vec<u8>>> {
    let out = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&out);
    std::thread::spawn(move || {
        let mut master = master;
        let mut buf = [0u8; 4096];
        // Ends with EIO once the child has exited and no slave fd is left open.
        while let Ok(n) = master.read(&mut buf) {
            if n == 0 {
                break;
            }
            sink.lock().unwrap().extend_from_slice(&buf[..n]);
        }
    });
    out
}

/// The screen as the console drew it, replayed onto a `cols` × `rows` grid.
pub fn screen_text(raw: &[u8], cols: usize, rows: usize) -> String {
    let s = String::from_utf8_lossy(raw);
    let mut grid = vec![vec![' '; cols]; rows];
    let (mut r, mut c) = (0usize, 0usize);
    let mut chars = s.chars().peekable();
    while let Some(ch) = chars.next() {
        if ch == '\x1b' {
            if chars.peek() != Some(&'[') {
                chars.next();
                continue;
            }
            chars.next();
            let mut params = String::new();
            let mut fin = ' ';
            for d in chars.by_ref() {
                if ('@'..='~').contains(&d) {
                    fin = d;
                    break;
                }
                params.push(d);
            }
            if fin == 'H' {
                let mut it = params.split(';').map(|v| v.parse::<usize>().unwrap_or(1));
                r = it.next().unwrap_or(1).saturating_sub(1);
                c = it.next().unwrap_or(1).saturating_sub(1);
            } else if fin == 'J' && params == "2" {
                grid = vec![vec![' '; cols]; rows];
            }
        } else if ch == '\r' {
            c = 0;
        } else if ch == '\n' {
            r += 1;
        } else if !ch.is_control() {
            if r < rows && c < cols {
                grid[r][c] = ch;
            }
            c += 1;
        }
    }
    grid.iter()
        .map(|row| row.iter().collect::<String>().trim_end().to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

/// A console child on a pty; killed and reaped on drop.
pub struct Console {
    pub child: Option<Child>,
    pub keys: std::fs::File,
    pub output: Arc<Mutex<Vec<u8>>>,
    pub cols: u16,
    pub rows: u16,
}

impl Console {
    /// Start `cmd` (the pact binary and its arguments) as a terminal emulator starts a shell:
    /// a new session whose controlling terminal is the pty.
    pub fn spawn(mut cmd: Command, cols: u16, rows: u16) -> Console {
        let (master, slave) = open_terminal(cols, rows);
        let slave_fd = slave.as_raw_fd();
        cmd.env("TERM", "xterm-256color")
            .stdin(Stdio::from(slave.try_clone().unwrap()))
            .stdout(Stdio::from(slave.try_clone().unwrap()))
            .stderr(Stdio::piped());
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                if libc::setsid() < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::ioctl(slave_fd, libc::TIOCSCTTY, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.spawn().expect("the pact binary starts");
        drop(slave);
        let keys = std::fs::File::from(master.try_clone().unwrap());
        let output = drain(std::fs::File::from(master));
        Console {
            child: Some(child),
            keys,
            output,
            cols,
            rows,
        }
    }

    /// The screen now.
    pub fn shown(&self) -> String {
        screen_text(
            &self.output.lock().unwrap(),
            self.cols as usize,
            self.rows as usize,
        )
    }

    /// Everything written so far as text (escape sequences included).
    pub fn raw(&self) -> String {
        String::from_utf8_lossy(&self.output.lock().unwrap()).into_owned()
    }

    pub fn wait_for(&self, what: &str, timeout: Duration, mut ok: impl FnMut(&Console) -> bool) {
        let deadline = Instant::now() + timeout;
        while !ok(self) {
            if Instant::now() > deadline {
                panic!(
                    "timed out waiting for {what}; the console shows:\n{}",
                    self.shown()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
