//! `firmware-sim check-golden <dir>`: checks this simulator against gym-pusht golden data.

use std::path::PathBuf;
use std::process::ExitCode;

fn usage() -> ExitCode {
    eprintln!("usage: firmware-sim check-golden <dir>");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.as_slice() {
        [cmd, dir] if cmd == "check-golden" => {
            match firmware_sim::golden::check_dir(&PathBuf::from(dir)) {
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
        _ => usage(),
    }
}
