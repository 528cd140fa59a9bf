//! The simulated socketcand server's end: the element splitter and the parser of what a client
//! sends, on an arbitrary byte stream cut into arbitrary TCP reads. Never panics, keeps its
//! buffer bounded, and a parsed `send` formatted as a client writes it parses back the same.
#![no_main]

use hexd_drive::drive::socketcand::{
    ClientMsg, ElementSplitter, MAX_ELEMENT_LEN, format_send, parse_client,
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
            match parse_client(&text) {
                Ok(ClientMsg::Send(frame)) => {
                    let line = format_send(&frame);
                    let mut again = ElementSplitter::new();
                    again.push(line.as_bytes());
                    let inner = again
                        .next_element()
                        .expect("one element")
                        .expect("well formed");
                    match parse_client(&inner) {
                        Ok(ClientMsg::Send(f2)) => assert_eq!(f2, frame),
                        other => panic!("{line:?} parsed as {other:?}"),
                    }
                }
                Ok(ClientMsg::Open(ch)) => assert!(ch.chars().count() <= 32),
                _ => {}
            }
        }
        assert!(
            splitter.pending() <= MAX_ELEMENT_LEN + 1,
            "buffer grew to {}",
            splitter.pending()
        );
    }
});
