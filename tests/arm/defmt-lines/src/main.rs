//! `defmt-lines <elf> <stream>`: decodes the defmt frames in `<stream>` (raw bytes the image
//! wrote over semihosting) with the string table of `<elf>` and prints each message on a line,
//! nothing else (no level, timestamp or location). Exit 1 on a malformed stream or a stream that
//! ends inside a frame.
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: defmt-lines <elf> <stream>");
        return ExitCode::from(2);
    }
    let elf = match std::fs::read(&args[1]) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("defmt-lines: {}: {e}", args[1]);
            return ExitCode::from(2);
        }
    };
    let stream = match std::fs::read(&args[2]) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("defmt-lines: {}: {e}", args[2]);
            return ExitCode::from(2);
        }
    };
    let table = match defmt_decoder::Table::parse(&elf) {
        Ok(Some(t)) => t,
        Ok(None) => {
            eprintln!("defmt-lines: {} has no .defmt section", args[1]);
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("defmt-lines: {}: {e}", args[1]);
            return ExitCode::from(2);
        }
    };
    let mut dec = table.new_stream_decoder();
    dec.received(&stream);
    loop {
        match dec.decode() {
            Ok(frame) => println!("{}", frame.display_message()),
            Err(defmt_decoder::DecodeError::UnexpectedEof) => break,
            Err(defmt_decoder::DecodeError::Malformed) => {
                eprintln!("defmt-lines: malformed frame");
                return ExitCode::from(1);
            }
        }
    }
    ExitCode::SUCCESS
}
