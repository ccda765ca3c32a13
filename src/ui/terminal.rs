//! The terminal: raw mode + alternate screen on entry, always restored on exit, on drop
//! (unwind) and from a panic hook that sends E-STOP to the control loop first.

use std::io::{self, Stdout};
use std::sync::mpsc::Sender;
use std::sync::Mutex;

use crossterm::cursor::{Hide, Show};
use crossterm::execute;
use crossterm::terminal::{
    disable_raw_mode, enable_raw_mode, EnterAlternateScreen, LeaveAlternateScreen,
};
use ratatui::backend::CrosstermBackend;
use ratatui::Terminal;

use crate::control::snapshot::Command;

/// The ratatui terminal the console draws on.
pub type ConsoleTerminal = Terminal<CrosstermBackend<Stdout>>;

/// Put the terminal back: leave the alternate screen, show the cursor, cooked mode.
/// Safe to call more than once.
pub fn restore() {
    let _ = disable_raw_mode();
    let _ = execute!(io::stdout(), LeaveAlternateScreen, Show);
}

/// Owns the terminal while the console runs; restores it when dropped.
pub struct TerminalGuard {
    pub terminal: ConsoleTerminal,
}

impl TerminalGuard {
    /// Enter raw mode and the alternate screen, and install the panic hook: on any panic the
    /// hook sends [`Command::EStop`] through `estop`, restores the terminal, then runs the
    /// previous hook (which prints the message).
    pub fn enter(estop: Sender<Command>) -> io::Result<TerminalGuard> {
        install_panic_hook(estop);
        enable_raw_mode()?;
        if let Err(e) = execute!(io::stdout(), EnterAlternateScreen, Hide) {
            restore();
            return Err(e);
        }
        match Terminal::new(CrosstermBackend::new(io::stdout())) {
            Ok(terminal) => Ok(TerminalGuard { terminal }),
            Err(e) => {
                restore();
                Err(e)
            }
        }
    }
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore();
    }
}

fn install_panic_hook(estop: Sender<Command>) {
    let estop = Mutex::new(estop);
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if let Ok(tx) = estop.lock() {
            let _ = tx.send(Command::EStop { at: None });
        }
        restore();
        previous(info);
    }));
}
