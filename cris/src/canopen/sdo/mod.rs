//! SDO (CiA 301 §7.2.4): the codec of requests and responses, the named abort codes, and a
//! non-blocking client for expedited and segmented transfers.
//!
//! Every SDO frame has 8 bytes. Byte 0 is the command specifier; bytes 1–2 the index (little
//! endian), byte 3 the sub-index, bytes 4–7 data or size. Client to server (`0x600+node`):
//!
//! | byte 0                | request                                        |
//! |-----------------------|------------------------------------------------|
//! | `0x23/27/2B/2F`       | expedited download of 4/3/2/1 bytes            |
//! | `0x21`                | initiate segmented download, size in bytes 4–7 |
//! | `000t nnnc`           | download segment (toggle t, 7−n bytes, c last)  |
//! | `0x40`                | initiate upload                                |
//! | `011t 0000`           | upload segment                                 |
//! | `0x80`                | abort, code in bytes 4–7                        |
//!
//! Server to client (`0x580+node`): `0x60` download initiated, `001t 0000` segment
//! acknowledged, `0x43/47/4B/4F` expedited upload of 4/3/2/1 bytes, `0x41` segmented upload
//! with size, `000t nnnc` upload segment, `0x80` abort. Block transfers (command specifiers 5
//! and 6) are not supported: the client never starts one, and the codec reports them as
//! [`SdoRequest::Block`] so that a server can abort them.

mod client;
mod codec;
pub(crate) mod error;

pub use client::{SdoClient, SdoProgress};
pub use codec::{
    SdoData, SdoDecodeError, SdoRequest, SdoResponse, decode_request, decode_response,
    encode_client_abort, encode_download_expedited, encode_download_initiate,
    encode_download_response, encode_download_segment, encode_download_segment_ack,
    encode_server_abort, encode_upload_expedited, encode_upload_initiate, encode_upload_initiated,
    encode_upload_segment, encode_upload_segment_response,
};
pub use error::{SDO_BUFFER, SdoAbortCode, SdoError};
