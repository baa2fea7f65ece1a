//! `hw-bridge-guardian`: started by the HwBridge FMU beside every real card, it turns the
//! heater off when the master dies or freezes (see `hw_bridge::guardian`).

use std::process::ExitCode;

fn main() -> ExitCode {
    let arguments: Vec<String> = std::env::args().skip(1).collect();
    let [orders] = arguments.as_slice() else {
        eprintln!("hw-bridge-guardian: expects its orders as one argument; it is started by the HwBridge FMU, not by hand");
        return ExitCode::from(2);
    };
    ExitCode::from(hw_bridge::guardian::watch::run(orders) as u8)
}
