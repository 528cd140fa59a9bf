//! hexd's socketcand client end: the element splitter and the parser of what a server sends,
//! on an arbitrary byte stream cut into arbitrary TCP reads. Never panics, keeps its buffer
//! bounded, and a parsed frame formatted as socketcand would parses back to the same frame.
#![no_main]

use std::time::Duration;

use hexd_drive::drive::socketcand::{
    ElementSplitter, MAX_ELEMENT_LEN, ServerMsg, format_frame, parse_server,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&cut, stream)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(cut).max(1);
    let mut splitter = ElementSplitter::new();
    for part in stream.chunks(chunk) {
        splitter.push(part);
        while let Some(el) = splitter.next_element() {
            let Ok(text) = el else { continue };
            assert!(text.len() <= MAX_ELEMENT_LEN);
            if let Ok(ServerMsg::Frame { frame, timestamp_s }) = parse_server(&text) {
                assert!(timestamp_s.is_finite());
                let line = format_frame(&frame, Duration::from_millis(1_700_000_000_123));
                let mut again = ElementSplitter::new();
                again.push(line.as_bytes());
                let inner = again
                    .next_element()
                    .expect("one element")
                    .expect("well formed");
                match parse_server(&inner) {
                    Ok(ServerMsg::Frame { frame: f2, .. }) => assert_eq!(f2, frame),
                    other => panic!("{line:?} parsed as {other:?}"),
                }
            }
        }
        assert!(
            splitter.pending() <= MAX_ELEMENT_LEN + 1,
            "buffer grew to {}",
            splitter.pending()
        );
    }
});
