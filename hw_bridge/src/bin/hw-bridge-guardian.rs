//! `hw-bridge-guardian`: started by the HwBridge FMU beside every real card, it turns the
//! heater off when the master dies or freezes (see `hw_bridge::guardian`).

use std::process::ExitCode;

fn main() -> ExitCode {
    if std::env::args().len() > 1 {
        eprintln!("hw-bridge-guardian: takes no arguments; it is started by the HwBridge FMU, which gives it its orders on descriptor 3");
        return ExitCode::from(2);
    }
    ExitCode::from(hw_bridge::guardian::watch::run() as u8)
}
