//! The byte protocol between the `socket` backend (and the guardian) and `hw-rig-emulator`:
//! a card's port I/O over a stream socket, one request and one answer at a time.
//!
//! Requests (integers little-endian):
//! - `H` session `u64`, pid `u32`: join the card. Session 0 asks for the card; another
//!   joins the session it names (the guardian beside its FMU). Answered with the session.
//! - `R` offset `u16`: read a byte; answered with it.
//! - `W` offset `u16`, value `u8`: write a byte.
//! - `N` length `u16`, UTF-8 text: a note for the trace (why the guardian acted).
//!
//! Answers: `0` then the payload (the session `u64`, the byte read, or nothing), or `1`,
//! length `u16` and a UTF-8 message saying why the request was refused.

use std::io::{self, Read, Write};

/// The longest note or refusal, in bytes.
pub const MAX_TEXT: usize = 1024;

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    Hello { session: u64, pid: u32 },
    Read { offset: u16 },
    Write { offset: u16, value: u8 },
    Note(String),
}

fn read_array<const N: usize>(stream: &mut impl Read) -> io::Result<[u8; N]> {
    let mut bytes = [0; N];
    stream.read_exact(&mut bytes)?;
    Ok(bytes)
}

fn invalid(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, message)
}

/// Reads a length-prefixed UTF-8 text of at most [`MAX_TEXT`] bytes.
fn read_text(stream: &mut impl Read) -> io::Result<String> {
    let length = usize::from(u16::from_le_bytes(read_array(stream)?));
    if length > MAX_TEXT {
        return Err(invalid(format!(
            "a text of {length} bytes is longer than the {MAX_TEXT} allowed"
        )));
    }
    let mut bytes = vec![0; length];
    stream.read_exact(&mut bytes)?;
    String::from_utf8(bytes).map_err(|_| invalid("a text is not UTF-8".to_owned()))
}

fn text_bytes(text: &str) -> Vec<u8> {
    let mut end = text.len().min(MAX_TEXT);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = (end as u16).to_le_bytes().to_vec();
    bytes.extend_from_slice(&text.as_bytes()[..end]);
    bytes
}

impl Request {
    /// The request's bytes on the wire.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Request::Hello { session, pid } => {
                [&[b'H'][..], &session.to_le_bytes(), &pid.to_le_bytes()].concat()
            }
            Request::Read { offset } => [&[b'R'][..], &offset.to_le_bytes()].concat(),
            Request::Write { offset, value } => {
                [&[b'W'][..], &offset.to_le_bytes(), &[*value]].concat()
            }
            Request::Note(text) => [vec![b'N'], text_bytes(text)].concat(),
        }
    }

    /// The next request, or `None` at a clean end of the stream.
    pub fn decode(stream: &mut impl Read) -> io::Result<Option<Request>> {
        let mut kind = [0u8];
        if stream.read(&mut kind)? == 0 {
            return Ok(None);
        }
        Ok(Some(match kind[0] {
            b'H' => Request::Hello {
                session: u64::from_le_bytes(read_array(stream)?),
                pid: u32::from_le_bytes(read_array(stream)?),
            },
            b'R' => Request::Read {
                offset: u16::from_le_bytes(read_array(stream)?),
            },
            b'W' => {
                let offset = u16::from_le_bytes(read_array(stream)?);
                Request::Write {
                    offset,
                    value: read_array::<1>(stream)?[0],
                }
            }
            b'N' => Request::Note(read_text(stream)?),
            other => {
                return Err(invalid(format!(
                    "request kind {other:#04x} is not one of H, R, W, N"
                )))
            }
        }))
    }
}

/// Writes an accepted answer with its payload.
pub fn accept(stream: &mut impl Write, payload: &[u8]) -> io::Result<()> {
    stream.write_all(&[&[0u8][..], payload].concat())
}

/// Writes a refusal.
pub fn refuse(stream: &mut impl Write, message: &str) -> io::Result<()> {
    stream.write_all(&[vec![1u8], text_bytes(message)].concat())
}

/// Reads an answer: the payload of `N` bytes, or the refusal's message.
pub fn answer<const N: usize>(stream: &mut impl Read) -> io::Result<Result<[u8; N], String>> {
    match read_array::<1>(stream)?[0] {
        0 => Ok(Ok(read_array(stream)?)),
        1 => Ok(Err(read_text(stream)?)),
        other => Err(invalid(format!(
            "answer kind {other:#04x} is neither 0 nor 1"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_request_comes_back_as_it_went() {
        let requests = [
            Request::Hello {
                session: 0x0123_4567_89AB_CDEF,
                pid: 4242,
            },
            Request::Read { offset: 0x0F },
            Request::Write {
                offset: 5,
                value: 0xA5,
            },
            Request::Note("no heartbeat: the master froze".to_owned()),
        ];
        let bytes: Vec<u8> = requests.iter().flat_map(Request::encode).collect();
        // By hand: H, 8 bytes, 4 bytes; R, 2; W, 2, 1; N, 2, 30 text bytes.
        assert_eq!(bytes.len(), 13 + 3 + 4 + 3 + 30);
        let mut stream = &bytes[..];
        for request in requests {
            assert_eq!(Request::decode(&mut stream).unwrap(), Some(request));
        }
        assert_eq!(Request::decode(&mut stream).unwrap(), None);
    }

    #[test]
    fn bad_bytes_are_refused_with_a_reason() {
        let error = Request::decode(&mut &b"Z"[..]).unwrap_err();
        assert_eq!(
            error.to_string(),
            "request kind 0x5a is not one of H, R, W, N"
        );
        let long = [&[b'N'][..], &2000u16.to_le_bytes()].concat();
        assert!(Request::decode(&mut &long[..])
            .unwrap_err()
            .to_string()
            .contains("2000 bytes is longer than the 1024 allowed"));
        let truncated = [b'W', 1];
        assert_eq!(
            Request::decode(&mut &truncated[..]).unwrap_err().kind(),
            io::ErrorKind::UnexpectedEof
        );
        let not_utf8 = [b'N', 1, 0, 0xFF];
        assert_eq!(
            Request::decode(&mut &not_utf8[..]).unwrap_err().to_string(),
            "a text is not UTF-8"
        );
    }

    #[test]
    fn answers_carry_a_payload_or_a_refusal() {
        let mut bytes = Vec::new();
        accept(&mut bytes, &[7]).unwrap();
        refuse(&mut bytes, "the card is in use").unwrap();
        let mut stream = &bytes[..];
        assert_eq!(answer::<1>(&mut stream).unwrap(), Ok([7]));
        assert_eq!(
            answer::<1>(&mut stream).unwrap(),
            Err("the card is in use".to_owned())
        );
    }
}
