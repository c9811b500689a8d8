//! `firmware-sim check-golden <dir>`: the simulator against a folder in the gym-pusht golden
//! format, one line per check; exit 1 when a check fails, 2 when the folder cannot be read.

use std::path::Path;
use std::process::ExitCode;

/// Runs `firmware-sim check-golden`.
pub fn run(dir: &Path) -> ExitCode {
    match firmware_sim::golden::check_dir(dir) {
        Ok(lines) => {
            let mut fail = 0;
            for l in &lines {
                println!("{l}");
                fail += (!l.pass) as usize;
            }
            println!("{} checks, {} failed", lines.len(), fail);
            if fail == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
