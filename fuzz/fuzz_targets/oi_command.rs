//! The robot-side OI command parser (`Command::parse`, what the emulator runs on the bytes the
//! driver sends) over a whole byte stream, as a robot reads it: parse, consume, repeat; skip
//! an unknown opcode; stop at an incomplete command. Invariants: a command uses at least one and
//! at most the remaining bytes; a command the driver can emit re-emits to exactly the bytes it
//! was parsed from (Pause/Resume normalises its flag byte to 0/1).
//! Input: byte 0 bit 0 = model, the rest is the stream.
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_hal::oi::command::{EmitError, ParseError};
use spfc_hal::oi::{Command, Model};

fuzz_target!(|data: &[u8]| {
    let Some((&m, mut rest)) = data.split_first() else {
        return;
    };
    let model = if m & 1 == 0 {
        Model::Create1
    } else {
        Model::Create2
    };
    let mut buf = [0u8; 600]; // longest command: Song, 3 + 2 × 255 bytes
    while !rest.is_empty() {
        match Command::parse(rest, model) {
            Ok((cmd, used)) => {
                assert!(
                    (1..=rest.len()).contains(&used),
                    "used {used} of {}",
                    rest.len()
                );
                let (bytes, tail) = rest.split_at(used);
                match cmd.emit(&mut buf) {
                    Ok(n) => {
                        let mut want = bytes.to_vec();
                        if let Command::PauseResume(on) = cmd {
                            want[1] = u8::from(on);
                        }
                        assert_eq!(&buf[..n], &want[..], "{cmd:?} round-trips");
                        assert_eq!(n, cmd.buffer_len());
                    }
                    Err(EmitError::NotEmittable) => {
                        assert!(matches!(cmd, Command::Other { .. }));
                        assert_eq!(cmd.buffer_len(), used);
                    }
                    Err(e) => panic!("{cmd:?}: {e}"),
                }
                rest = tail;
            }
            Err(ParseError::UnknownOpcode(op)) => {
                assert_eq!(op, rest[0]);
                rest = &rest[1..];
            }
            Err(ParseError::Incomplete { needed }) => {
                assert!(needed > rest.len(), "needs {needed}, has {}", rest.len());
                break;
            }
        }
    }
});
