//! SDO client against SDO server, in memory: frames are passed by hand.

use sono_canopen::sdo::{AbortCode, ObjectDictionary, SdoClient, SdoError, SdoEvent, SdoServer};
use sono_canopen::{CanFrame, NodeId};

const NODE: NodeId = match NodeId::new(5) {
    Ok(n) => n,
    Err(_) => panic!(),
};
const TIMEOUT_US: u64 = 10_000;

/// A dictionary of byte strings; 0x1008 (device name) is read-only, 0x2000 write-only.
#[derive(Default)]
struct TestOd {
    entries: Vec<((u16, u8), Vec<u8>)>,
    writes: usize,
}

impl TestOd {
    fn with(mut self, index: u16, sub: u8, v: &[u8]) -> Self {
        self.entries.push(((index, sub), v.to_vec()));
        self
    }
    fn get(&self, index: u16, sub: u8) -> Option<&[u8]> {
        self.entries
            .iter()
            .find(|(k, _)| *k == (index, sub))
            .map(|(_, v)| v.as_slice())
    }
}

impl ObjectDictionary for TestOd {
    fn read(&self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode> {
        if index == 0x2000 {
            return Err(AbortCode::WriteOnly);
        }
        let v = self.get(index, sub).ok_or(AbortCode::NoSuchObject)?;
        let dst = buf.get_mut(..v.len()).ok_or(AbortCode::OutOfMemory)?;
        dst.copy_from_slice(v);
        Ok(v.len())
    }
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        if index == 0x1008 {
            return Err(AbortCode::ReadOnly);
        }
        self.writes += 1;
        match self.entries.iter_mut().find(|(k, _)| *k == (index, sub)) {
            Some((_, v)) => *v = data.to_vec(),
            None => self.entries.push(((index, sub), data.to_vec())),
        }
        Ok(())
    }
}

/// Runs a transfer to its end by bouncing frames between client and server; returns the final
/// event and the number of request frames sent.
fn run(
    client: &mut SdoClient<64>,
    server: &mut SdoServer<64>,
    od: &mut TestOd,
    first: CanFrame,
) -> (SdoEvent, usize) {
    let mut request = first;
    let mut frames = 1;
    for _ in 0..100 {
        let response = server
            .on_frame(od, &request, 0)
            .expect("server answers every request");
        match client
            .on_frame(&response, 0)
            .expect("client takes every response")
        {
            SdoEvent::Send(next) => {
                request = next;
                frames += 1;
            }
            done => return (done, frames),
        }
    }
    panic!("transfer did not end");
}

fn pair() -> (SdoClient<64>, SdoServer<64>) {
    (
        SdoClient::new(NODE, TIMEOUT_US),
        SdoServer::new(NODE, TIMEOUT_US),
    )
}

#[test]
fn expedited_download_writes_one_to_four_bytes() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default();
    for data in [&[8u8][..], &[1, 2], &[1, 2, 3], &[0xE8, 0x03, 0, 0]] {
        let f = c.start_download(0x6060, 0, data, 0).unwrap();
        let expected_cs = [0x2F, 0x2B, 0x27, 0x23][data.len() - 1];
        assert_eq!(f.data()[0], expected_cs);
        assert_eq!(f.id(), 0x605);
        let (ev, frames) = run(&mut c, &mut s, &mut od, f);
        assert_eq!(
            ev,
            SdoEvent::Downloaded {
                index: 0x6060,
                sub: 0
            }
        );
        assert_eq!(frames, 1);
        assert_eq!(od.get(0x6060, 0), Some(data));
    }
}

#[test]
fn expedited_upload_reads_a_u32() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default().with(0x1000, 0, &[0x92, 0x01, 0x02, 0x00]);
    let f = c.start_upload(0x1000, 0, 0).unwrap();
    assert_eq!(f.data(), &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]);
    let (ev, _) = run(&mut c, &mut s, &mut od, f);
    assert_eq!(
        ev,
        SdoEvent::Uploaded {
            index: 0x1000,
            sub: 0,
            len: 4
        }
    );
    assert_eq!(c.data(), &[0x92, 0x01, 0x02, 0x00]);
}

#[test]
fn segmented_upload_reassembles_a_string() {
    let (mut c, mut s) = pair();
    let name = b"sono fake drive, CiA 402 CSP";
    let mut od = TestOd::default().with(0x1008, 0, name);
    let f = c.start_upload(0x1008, 0, 0).unwrap();
    let (ev, frames) = run(&mut c, &mut s, &mut od, f);
    assert_eq!(
        ev,
        SdoEvent::Uploaded {
            index: 0x1008,
            sub: 0,
            len: name.len()
        }
    );
    assert_eq!(c.data(), name);
    assert_eq!(frames, 1 + name.len().div_ceil(7));
}

#[test]
fn segmented_download_writes_the_whole_value_once() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default();
    for len in [5usize, 7, 14, 15, 64] {
        let data: Vec<u8> = (0..len as u8).collect();
        let f = c.start_download(0x2001, 3, &data, 0).unwrap();
        assert_eq!(f.data()[0], 0x21);
        assert_eq!(&f.data()[4..], &(len as u32).to_le_bytes());
        let before = od.writes;
        let (ev, frames) = run(&mut c, &mut s, &mut od, f);
        assert_eq!(
            ev,
            SdoEvent::Downloaded {
                index: 0x2001,
                sub: 3
            }
        );
        assert_eq!(frames, 1 + len.div_ceil(7));
        assert_eq!(od.get(0x2001, 3), Some(&data[..]));
        assert_eq!(od.writes, before + 1);
    }
}

#[test]
fn empty_value_uploads_as_a_zero_length_segmented_transfer() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default().with(0x2002, 0, &[]);
    let f = c.start_upload(0x2002, 0, 0).unwrap();
    let (ev, _) = run(&mut c, &mut s, &mut od, f);
    assert_eq!(
        ev,
        SdoEvent::Uploaded {
            index: 0x2002,
            sub: 0,
            len: 0
        }
    );
}

#[test]
fn server_abort_reaches_the_client_as_a_typed_error() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default().with(0x1008, 0, b"ro");
    let f = c.start_download(0x1008, 0, &[1], 0).unwrap();
    let (ev, _) = run(&mut c, &mut s, &mut od, f);
    assert_eq!(
        ev,
        SdoEvent::Failed {
            error: SdoError::Abort {
                index: 0x1008,
                sub: 0,
                code: AbortCode::ReadOnly
            },
            abort: None
        }
    );
    let f = c.start_upload(0x3000, 1, 0).unwrap();
    let (ev, _) = run(&mut c, &mut s, &mut od, f);
    assert!(matches!(
        ev,
        SdoEvent::Failed {
            error: SdoError::Abort {
                code: AbortCode::NoSuchObject,
                ..
            },
            ..
        }
    ));
    assert!(c.is_idle());
}

#[test]
fn aborted_segmented_download_leaves_the_object_unchanged() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default().with(0x2003, 0, b"old");
    let first = c
        .start_download(0x2003, 0, b"a much longer value", 0)
        .unwrap();
    let resp = s.on_frame(&mut od, &first, 0).unwrap();
    let SdoEvent::Send(seg) = c.on_frame(&resp, 0).unwrap() else {
        panic!()
    };
    let _ = s.on_frame(&mut od, &seg, 0).unwrap();
    let abort = c.cancel(AbortCode::General).unwrap();
    assert_eq!(abort.data()[0], 0x80);
    assert_eq!(s.on_frame(&mut od, &abort, 0), None);
    assert!(s.is_idle());
    assert_eq!(od.get(0x2003, 0), Some(&b"old"[..]));
}

#[test]
fn silent_server_times_out_and_the_client_sends_abort_05040000() {
    let mut c = SdoClient::<64>::new(NODE, TIMEOUT_US);
    c.start_upload(0x1000, 0, 1_000).unwrap();
    assert_eq!(c.poll(1_000 + TIMEOUT_US), None);
    let Some(SdoEvent::Failed {
        error,
        abort: Some(abort),
    }) = c.poll(1_001 + TIMEOUT_US)
    else {
        panic!()
    };
    assert_eq!(
        error,
        SdoError::Timeout {
            index: 0x1000,
            sub: 0
        }
    );
    assert_eq!(abort.id(), 0x605);
    assert_eq!(
        abort.data(),
        &[0x80, 0x00, 0x10, 0x00, 0x00, 0x00, 0x04, 0x05]
    );
    assert!(c.is_idle());
    assert_eq!(c.poll(u64::MAX), None);
}

#[test]
fn abandoned_segmented_transfer_times_out_on_the_server() {
    let (mut c, mut s) = pair();
    let mut od = TestOd::default().with(0x1008, 0, b"0123456789");
    let f = c.start_upload(0x1008, 0, 0).unwrap();
    assert!(s.on_frame(&mut od, &f, 0).is_some());
    assert!(!s.is_idle());
    assert_eq!(s.poll(TIMEOUT_US), None);
    let abort = s.poll(TIMEOUT_US + 1).unwrap();
    assert_eq!((abort.id(), abort.data()[0]), (0x585, 0x80));
    assert_eq!(
        u32::from_le_bytes(abort.data()[4..8].try_into().unwrap()),
        0x0504_0000
    );
}

#[test]
fn client_rejects_a_segment_with_the_wrong_toggle_bit() {
    let mut c = SdoClient::<64>::new(NODE, TIMEOUT_US);
    c.start_upload(0x1008, 0, 0).unwrap();
    // Initiate response: segmented, 10 bytes.
    let init = CanFrame::new(0x585, &[0x41, 0x08, 0x10, 0x00, 10, 0, 0, 0]).unwrap();
    assert!(matches!(c.on_frame(&init, 0), Some(SdoEvent::Send(_))));
    // First segment must carry toggle 0; this one has toggle 1.
    let bad = CanFrame::new(0x585, &[0x10, b'a', b'b', b'c', b'd', b'e', b'f', b'g']).unwrap();
    let Some(SdoEvent::Failed {
        error,
        abort: Some(abort),
    }) = c.on_frame(&bad, 0)
    else {
        panic!()
    };
    assert_eq!(
        error,
        SdoError::ToggleMismatch {
            index: 0x1008,
            sub: 0
        }
    );
    assert_eq!(
        u32::from_le_bytes(abort.data()[4..8].try_into().unwrap()),
        0x0503_0000
    );
}

#[test]
fn server_rejects_a_segment_with_the_wrong_toggle_bit() {
    let mut s = SdoServer::<64>::new(NODE, TIMEOUT_US);
    let mut od = TestOd::default();
    let init = CanFrame::new(0x605, &[0x21, 0x01, 0x20, 0x00, 10, 0, 0, 0]).unwrap();
    assert_eq!(s.on_frame(&mut od, &init, 0).unwrap().data()[0], 0x60);
    let seg0 = CanFrame::new(0x605, &[0x00, 1, 2, 3, 4, 5, 6, 7]).unwrap();
    assert_eq!(s.on_frame(&mut od, &seg0, 0).unwrap().data()[0], 0x20);
    // Second segment repeats toggle 0.
    let seg1 = CanFrame::new(0x605, &[0x05, 8, 9, 10, 0, 0, 0, 0]).unwrap();
    let abort = s.on_frame(&mut od, &seg1, 0).unwrap();
    assert_eq!(
        abort.data(),
        &[0x80, 0x01, 0x20, 0x00, 0x00, 0x00, 0x03, 0x05]
    );
    assert_eq!(od.writes, 0);
}

#[test]
fn upload_larger_than_the_client_buffer_is_aborted_with_out_of_memory() {
    let mut c = SdoClient::<8>::new(NODE, TIMEOUT_US);
    let mut s = SdoServer::<64>::new(NODE, TIMEOUT_US);
    let mut od = TestOd::default().with(0x1008, 0, b"longer than eight");
    let f = c.start_upload(0x1008, 0, 0).unwrap();
    let resp = s.on_frame(&mut od, &f, 0).unwrap();
    let Some(SdoEvent::Failed {
        error,
        abort: Some(abort),
    }) = c.on_frame(&resp, 0)
    else {
        panic!()
    };
    assert_eq!(
        error,
        SdoError::BufferTooSmall {
            index: 0x1008,
            sub: 0,
            capacity: 8
        }
    );
    assert_eq!(
        u32::from_le_bytes(abort.data()[4..8].try_into().unwrap()),
        0x0504_0005
    );
    assert_eq!(s.on_frame(&mut od, &abort, 0), None);
    assert!(s.is_idle());
}

#[test]
fn client_refuses_a_second_transfer_and_bad_lengths() {
    let mut c = SdoClient::<8>::new(NODE, TIMEOUT_US);
    assert_eq!(
        c.start_download(0x2000, 0, &[], 0),
        Err(SdoError::BadDownloadLength {
            len: 0,
            capacity: 8
        })
    );
    assert_eq!(
        c.start_download(0x2000, 0, &[0; 9], 0),
        Err(SdoError::BadDownloadLength {
            len: 9,
            capacity: 8
        })
    );
    c.start_upload(0x1000, 0, 0).unwrap();
    assert_eq!(c.start_upload(0x1000, 0, 0), Err(SdoError::Busy));
}

#[test]
fn response_for_another_object_fails_the_transfer() {
    let mut c = SdoClient::<8>::new(NODE, TIMEOUT_US);
    c.start_download(0x6060, 0, &[8], 0).unwrap();
    let wrong = CanFrame::new(0x585, &[0x60, 0x61, 0x60, 0x00, 0, 0, 0, 0]).unwrap();
    assert!(matches!(
        c.on_frame(&wrong, 0),
        Some(SdoEvent::Failed {
            error: SdoError::UnexpectedResponse {
                index: 0x6060,
                sub: 0,
                command: 0x60
            },
            ..
        })
    ));
}

#[test]
fn frames_of_other_nodes_and_short_frames_are_ignored() {
    let mut c = SdoClient::<8>::new(NODE, TIMEOUT_US);
    c.start_download(0x6060, 0, &[8], 0).unwrap();
    let other = CanFrame::new(0x586, &[0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]).unwrap();
    assert_eq!(c.on_frame(&other, 0), None);
    let short = CanFrame::new(0x585, &[0x60, 0x60, 0x60]).unwrap();
    assert_eq!(c.on_frame(&short, 0), None);
    assert!(!c.is_idle());
}

#[test]
fn block_transfer_requests_are_answered_with_invalid_command() {
    let mut s = SdoServer::<8>::new(NODE, TIMEOUT_US);
    let mut od = TestOd::default();
    let block = CanFrame::new(0x605, &[0xC6, 0x00, 0x10, 0x00, 0, 0, 0, 0]).unwrap();
    let abort = s.on_frame(&mut od, &block, 0).unwrap();
    assert_eq!(
        abort.data(),
        &[0x80, 0x00, 0x10, 0x00, 0x01, 0x00, 0x04, 0x05]
    );
}
