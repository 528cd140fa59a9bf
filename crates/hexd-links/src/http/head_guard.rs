//! A check of every request head before hyper parses it, so that a request hyper would refuse
//! with an empty body (its automatic 400, 414 and 431) is refused here with the API's JSON error
//! shape instead, and so that framing hyper would accept but RFC 9112 lets a server refuse is
//! refused:
//!
//! * a request line longer than [`MAX_REQUEST_LINE`] → 414; a head longer than [`MAX_HEAD`] or
//!   with more than [`MAX_HEADERS`] fields → 431;
//! * a head that does not parse, a request target that is not valid UTF-8 or not a URI → 400;
//! * `Content-Length` that is not a decimal number below 2⁶⁴, or given more than once → 400;
//! * both `Content-Length` and `Transfer-Encoding` (RFC 9112 §6.3: a request smuggling
//!   vector), or a `Transfer-Encoding` whose final coding is not `chunked` → 400.
//!
//! The guard sits in the connection's read path: it holds a head's bytes until the head is
//! complete and checked, then hands them to hyper; it follows each body (its length, or its
//! chunks) so it knows where the next head starts on a kept-alive connection. A refused head
//! is answered directly on the socket (`Connection: close`), the rest of what the client sends
//! is read and discarded for a moment (closing with unread data would reset the connection and
//! could lose the answer), and hyper then sees the end of the stream.

/// Longest request line (method, target, version).
pub const MAX_REQUEST_LINE: usize = 8 * 1024;
/// Longest request head (request line and header fields).
pub const MAX_HEAD: usize = 32 * 1024;
/// Most header fields in one head.
pub const MAX_HEADERS: usize = 100;

/// A refused head: what to answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    pub status: u16,
    pub message: String,
}

impl Rejection {
    fn new(status: u16, message: impl Into<String>) -> Rejection {
        Rejection {
            status,
            message: message.into(),
        }
    }

    /// The complete HTTP/1.1 answer: a JSON error body, then close.
    pub fn response(&self) -> Vec<u8> {
        let (reason, code) = match self.status {
            414 => ("URI Too Long", "uri_too_long"),
            431 => ("Request Header Fields Too Large", "header_fields_too_large"),
            _ => ("Bad Request", "bad_request"),
        };
        let body = serde_json::json!({"error": code, "message": self.message}).to_string();
        format!(
            "HTTP/1.1 {} {reason}\r\ncontent-type: application/json\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
            self.status,
            body.len()
        )
        .into_bytes()
    }
}

/// Where the guard is in the byte stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Framing {
    /// Collecting a request head.
    Head,
    /// Inside a body of this many more bytes.
    Body(u64),
    /// Inside a chunked body.
    Chunked(Chunk),
    /// Not following any more (an upgrade, or chunked framing hyper will refuse itself).
    Passthrough,
}

/// The chunked-body state machine (RFC 9112 §7.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Chunk {
    Size { value: u64, digits: u32 },
    Ext { value: u64 },
    SizeLf { value: u64 },
    Data(u64),
    DataCr,
    DataLf,
    TrailerStart,
    TrailerLine,
    TrailerLineLf,
    EndLf,
}

/// What one step of the chunk machine did.
enum ChunkStep {
    /// Consumed this many bytes; still in the body.
    More(usize),
    /// Consumed this many bytes; the body ended.
    Done(usize),
    /// Not chunked framing.
    Malformed,
}

impl Chunk {
    fn step(&mut self, data: &[u8]) -> ChunkStep {
        if let Chunk::Data(n) = self {
            let k = (*n).min(data.len() as u64) as usize;
            *n -= k as u64;
            if *n == 0 {
                *self = Chunk::DataCr;
            }
            return ChunkStep::More(k);
        }
        let Some(&b) = data.first() else {
            return ChunkStep::More(0);
        };
        *self = match (*self, b) {
            (Chunk::Size { value, digits }, _) if b.is_ascii_hexdigit() => {
                let d = u64::from((b as char).to_digit(16).unwrap_or(0));
                match value.checked_mul(16).and_then(|v| v.checked_add(d)) {
                    Some(value) if digits < 16 => Chunk::Size {
                        value,
                        digits: digits + 1,
                    },
                    _ => return ChunkStep::Malformed,
                }
            }
            (Chunk::Size { value, digits }, b';' | b' ' | b'\t') if digits > 0 => {
                Chunk::Ext { value }
            }
            (Chunk::Size { value, digits }, b'\r') if digits > 0 => Chunk::SizeLf { value },
            (Chunk::Ext { value }, b'\r') => Chunk::SizeLf { value },
            (Chunk::Ext { value }, _) => Chunk::Ext { value },
            (Chunk::SizeLf { value: 0 }, b'\n') => Chunk::TrailerStart,
            (Chunk::SizeLf { value }, b'\n') => Chunk::Data(value),
            (Chunk::DataCr, b'\r') => Chunk::DataLf,
            (Chunk::DataLf, b'\n') => Chunk::Size {
                value: 0,
                digits: 0,
            },
            (Chunk::TrailerStart, b'\r') => Chunk::EndLf,
            (Chunk::TrailerLine, b'\r') => Chunk::TrailerLineLf,
            (Chunk::TrailerStart | Chunk::TrailerLine, _) => Chunk::TrailerLine,
            (Chunk::TrailerLineLf, b'\n') => Chunk::TrailerStart,
            (Chunk::EndLf, b'\n') => return ChunkStep::Done(1),
            _ => return ChunkStep::Malformed,
        };
        ChunkStep::More(1)
    }
}

/// The guard of one connection.
#[derive(Debug)]
pub struct HeadGuard {
    framing: Framing,
    /// The head being collected.
    head: Vec<u8>,
}

impl Default for HeadGuard {
    fn default() -> Self {
        HeadGuard {
            framing: Framing::Head,
            head: Vec::new(),
        }
    }
}

impl HeadGuard {
    /// Pass `data` (just read from the client) through: checked bytes are appended to `out`
    /// (for hyper); a refused head ends the stream with its [`Rejection`] (what was appended
    /// before it, earlier requests, still goes to hyper).
    pub fn feed(&mut self, data: &[u8], out: &mut Vec<u8>) -> Result<(), Rejection> {
        let mut cur: std::borrow::Cow<'_, [u8]> = std::borrow::Cow::Borrowed(data);
        let mut pos = 0;
        while pos < cur.len() {
            let rest = &cur[pos..];
            match &mut self.framing {
                Framing::Passthrough => {
                    out.extend_from_slice(rest);
                    return Ok(());
                }
                Framing::Body(n) => {
                    let k = (*n).min(rest.len() as u64) as usize;
                    out.extend_from_slice(&rest[..k]);
                    *n -= k as u64;
                    if *n == 0 {
                        self.framing = Framing::Head;
                    }
                    pos += k;
                }
                Framing::Chunked(c) => match c.step(rest) {
                    ChunkStep::More(k) => {
                        out.extend_from_slice(&rest[..k]);
                        pos += k;
                    }
                    ChunkStep::Done(k) => {
                        out.extend_from_slice(&rest[..k]);
                        pos += k;
                        self.framing = Framing::Head;
                    }
                    ChunkStep::Malformed => self.framing = Framing::Passthrough,
                },
                Framing::Head => {
                    // Empty lines before a request line are ignored (RFC 9112 §2.2); hyper
                    // skips them too.
                    if self.head.is_empty() {
                        let skip = rest
                            .iter()
                            .take_while(|&&b| b == b'\r' || b == b'\n')
                            .count();
                        if skip > 0 {
                            out.extend_from_slice(&rest[..skip]);
                            pos += skip;
                            continue;
                        }
                    }
                    let searched = self.head.len().saturating_sub(3);
                    self.head.extend_from_slice(rest);
                    match head_end(&self.head, searched) {
                        Some(end) => {
                            let after = self.head.split_off(end);
                            let head = std::mem::take(&mut self.head);
                            if let Err(r) = self.check(&head) {
                                self.framing = Framing::Passthrough;
                                return Err(r);
                            }
                            out.extend_from_slice(&head);
                            cur = std::borrow::Cow::Owned(after);
                            pos = 0;
                        }
                        None => {
                            let line_len = self
                                .head
                                .iter()
                                .position(|&b| b == b'\n')
                                .unwrap_or(self.head.len());
                            if line_len > MAX_REQUEST_LINE {
                                self.framing = Framing::Passthrough;
                                return Err(Rejection::new(
                                    414,
                                    format!("request line longer than {MAX_REQUEST_LINE} bytes"),
                                ));
                            }
                            if self.head.len() > MAX_HEAD {
                                self.framing = Framing::Passthrough;
                                return Err(Rejection::new(
                                    431,
                                    format!("request head longer than {MAX_HEAD} bytes"),
                                ));
                            }
                            return Ok(());
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The bytes of a head still being collected (handed to hyper as they are when the client
    /// closes, so hyper sees the same truncated request it would have without the guard).
    pub fn take_partial_head(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.head)
    }

    /// Check a complete head and set the framing of what follows it.
    fn check(&mut self, head: &[u8]) -> Result<(), Rejection> {
        let line_len = head.iter().position(|&b| b == b'\n').unwrap_or(head.len());
        if line_len > MAX_REQUEST_LINE {
            return Err(Rejection::new(
                414,
                format!("request line longer than {MAX_REQUEST_LINE} bytes"),
            ));
        }
        if head.len() > MAX_HEAD {
            return Err(Rejection::new(
                431,
                format!("request head longer than {MAX_HEAD} bytes"),
            ));
        }
        let mut fields = [httparse::EMPTY_HEADER; MAX_HEADERS];
        let mut req = httparse::Request::new(&mut fields);
        match req.parse(head) {
            Ok(httparse::Status::Complete(_)) => {}
            Ok(httparse::Status::Partial) => {
                return Err(Rejection::new(400, "incomplete request head"));
            }
            Err(httparse::Error::TooManyHeaders) => {
                return Err(Rejection::new(
                    431,
                    format!("more than {MAX_HEADERS} header fields"),
                ));
            }
            Err(e) => {
                let target = head[..line_len].split(|&b| b == b' ').nth(1);
                if target.is_some_and(|t| std::str::from_utf8(t).is_err()) {
                    return Err(Rejection::new(400, "the request target is not valid UTF-8"));
                }
                return Err(Rejection::new(400, format!("malformed request head: {e}")));
            }
        }
        let path = req.path.unwrap_or_default();
        if axum::http::Uri::try_from(path).is_err() {
            return Err(Rejection::new(400, "the request target is not a valid URI"));
        }
        let mut length: Option<u64> = None;
        let mut lengths = 0usize;
        let mut last_coding: Option<String> = None;
        let mut upgrade = req.method == Some("CONNECT");
        for f in req.headers.iter() {
            if f.name.eq_ignore_ascii_case("content-length") {
                lengths += 1;
                let v = f.value.trim_ascii();
                let n = std::str::from_utf8(v)
                    .ok()
                    .filter(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
                    .and_then(|s| s.parse::<u64>().ok());
                match n {
                    Some(n) => length = Some(n),
                    None => {
                        return Err(Rejection::new(
                            400,
                            "Content-Length must be one decimal number below 2^64",
                        ));
                    }
                }
            } else if f.name.eq_ignore_ascii_case("transfer-encoding") {
                let v = String::from_utf8_lossy(f.value);
                if let Some(c) = v.rsplit(',').map(str::trim).find(|c| !c.is_empty()) {
                    last_coding = Some(c.to_ascii_lowercase());
                } else {
                    last_coding = Some(String::new());
                }
            } else if f.name.eq_ignore_ascii_case("upgrade") {
                upgrade = true;
            }
        }
        if lengths > 1 {
            return Err(Rejection::new(400, "more than one Content-Length header"));
        }
        self.framing = match (length, last_coding) {
            (Some(_), Some(_)) => {
                return Err(Rejection::new(
                    400,
                    "both Content-Length and Transfer-Encoding: a request may have only one (RFC 9112 §6.3)",
                ));
            }
            (None, Some(c)) if c == "chunked" => Framing::Chunked(Chunk::Size {
                value: 0,
                digits: 0,
            }),
            (None, Some(_)) => {
                return Err(Rejection::new(
                    400,
                    "the final Transfer-Encoding of a request must be chunked",
                ));
            }
            (Some(0), None) | (None, None) => Framing::Head,
            (Some(n), None) => Framing::Body(n),
        };
        if upgrade {
            self.framing = Framing::Passthrough;
        }
        Ok(())
    }
}

/// The end of a request head (just past its empty line) in `buf`, searching from `from`;
/// bare LF line ends count as hyper counts them.
fn head_end(buf: &[u8], from: usize) -> Option<usize> {
    let mut i = from;
    while i < buf.len() {
        if buf[i] == b'\n' {
            match buf.get(i + 1) {
                Some(b'\n') => return Some(i + 2),
                Some(b'\r') if buf.get(i + 2) == Some(&b'\n') => return Some(i + 3),
                _ => {}
            }
        }
        i += 1;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(input: &[&[u8]]) -> (Vec<u8>, Option<Rejection>) {
        let mut g = HeadGuard::default();
        let mut out = Vec::new();
        for part in input {
            if let Err(r) = g.feed(part, &mut out) {
                return (out, Some(r));
            }
        }
        (out, None)
    }

    #[test]
    fn good_requests_pass_unchanged_in_any_split() {
        let stream: &[u8] = b"GET /a HTTP/1.1\r\nHost: x\r\n\r\n\
PUT /b HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nhello\
POST /c HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n3;x=1\r\nabc\r\n0\r\nT: v\r\n\r\n\
GET /d HTTP/1.1\nHost: x\n\n";
        for split in 1..stream.len() {
            let (a, b) = stream.split_at(split);
            let (out, rej) = run(&[a, b]);
            assert_eq!(rej, None, "split {split}");
            assert_eq!(out, stream, "split {split}");
        }
        let bytes: Vec<&[u8]> = stream.chunks(1).collect();
        assert_eq!(run(&bytes), (stream.to_vec(), None));
    }

    #[test]
    fn a_head_is_held_until_complete() {
        let mut g = HeadGuard::default();
        let mut out = Vec::new();
        g.feed(b"GET / HTTP/1.1\r\nHo", &mut out).unwrap();
        assert!(out.is_empty());
        g.feed(b"st: x\r\n\r\n", &mut out).unwrap();
        assert_eq!(out, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    }

    fn refused(head: &[u8]) -> Rejection {
        let (_, r) = run(&[head]);
        r.unwrap_or_else(|| panic!("accepted {:?}", String::from_utf8_lossy(head)))
    }

    #[test]
    fn bad_heads_are_refused_with_their_status() {
        let r = refused(b"GET /\xff\xfe HTTP/1.1\r\nHost: x\r\n\r\n");
        assert_eq!(r.status, 400);
        assert!(r.message.contains("UTF-8"), "{r:?}");
        let r = refused(b"PUT / HTTP/1.1\r\nContent-Length: 18446744073709551616\r\n\r\n");
        assert_eq!(r.status, 400);
        assert!(r.message.contains("Content-Length"));
        let r = refused(b"PUT / HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 1\r\n\r\nx");
        assert_eq!(r.status, 400);
        let r = refused(b"PUT / HTTP/1.1\r\nContent-Length: 1, 2\r\n\r\nx");
        assert_eq!(r.status, 400);
        let r = refused(
            b"POST / HTTP/1.1\r\nContent-Length: 3\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n",
        );
        assert_eq!(r.status, 400);
        assert!(r.message.contains("6.3"));
        let r = refused(b"POST / HTTP/1.1\r\nTransfer-Encoding: gzip\r\n\r\n");
        assert_eq!(r.status, 400);
        let long = format!("GET /{} HTTP/1.1\r\n", "a".repeat(MAX_REQUEST_LINE));
        assert_eq!(refused(long.as_bytes()).status, 414);
        let big = format!("GET / HTTP/1.1\r\nX: {}\r\n", "a".repeat(MAX_HEAD));
        assert_eq!(refused(big.as_bytes()).status, 431);
        let many: String = (0..=MAX_HEADERS).map(|k| format!("X-{k}: v\r\n")).collect();
        assert_eq!(
            refused(format!("GET / HTTP/1.1\r\n{many}\r\n").as_bytes()).status,
            431
        );
        assert_eq!(refused(b"GARBAGE\r\n\r\n").status, 400);
    }

    #[test]
    fn a_refused_head_after_a_good_request_keeps_the_good_one() {
        let (out, r) = run(&[b"GET / HTTP/1.1\r\n\r\nGET / HTTP/1.1\r\nContent-Length: x\r\n\r\n"]);
        assert_eq!(out, b"GET / HTTP/1.1\r\n\r\n");
        assert_eq!(r.map(|r| r.status), Some(400));
    }

    #[test]
    fn the_answer_is_json_with_a_matching_length() {
        for status in [400, 414, 431] {
            let text =
                String::from_utf8(Rejection::new(status, "why \"quoted\"").response()).unwrap();
            let (head, body) = text.split_once("\r\n\r\n").unwrap();
            assert!(head.starts_with(&format!("HTTP/1.1 {status} ")));
            let len: usize = head
                .lines()
                .find_map(|l| l.strip_prefix("content-length: "))
                .unwrap()
                .parse()
                .unwrap();
            assert_eq!(len, body.len());
            let v: serde_json::Value = serde_json::from_str(body).unwrap();
            assert_eq!(v["message"], "why \"quoted\"");
        }
    }
}
