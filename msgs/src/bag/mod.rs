//! rosbag2 bags in MCAP: reading single `.mcap` files and bag directories, and writing
//! rosbag2-compatible ones.
//!
//! Everything works on raw CDR bytes plus the schema name and definition text, so this module
//! does not depend on the message types. Reading never panics on bad input: the intact messages
//! come first, then a typed [`BagError`] saying where and why the data stopped being usable.
//!
//! ```no_run
//! use sssmnet_msgs::bag::{BagReader, BagWriter, QosProfile, WriterOptions};
//!
//! # fn main() -> Result<(), sssmnet_msgs::bag::BagError> {
//! let bag = BagReader::open("recording")?;
//! for topic in bag.topics() {
//!     println!("{} {} {:?}", topic.name, topic.schema_name, topic.message_count);
//! }
//! for message in bag.messages_on(["/left/image_raw"]) {
//!     let message = message?; // Truncated / Corrupt come last
//!     println!("{} {} bytes", message.log_time, message.data.len());
//! }
//!
//! let mut out = BagWriter::create("out", WriterOptions::default())?;
//! let topic = out.add_topic("/chatter", "std_msgs/msg/String", "string data\n",
//!                           &QosProfile::reliable(10), None)?;
//! out.write(topic, 1, 1, &[0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0])?;
//! out.finish()?;
//! # Ok(())
//! # }
//! ```

// Reading, bottom up: record framing and parsing, chunk decoding, a file's catalog, summary and
// data section, the opened file, its message stream; `reader` merges the files of a bag.
mod catalog;
mod chunk;
mod data_section;
pub mod error;
mod framing;
mod mcap_file;
pub mod metadata;
pub mod qos;
pub mod reader;
mod records;
mod stream;
mod summary;
pub mod writer;

pub use error::{BagError, BagResult};
pub use metadata::{BagMetadata, FileInformation, TopicWithMessageCount};
pub use qos::{Durability, History, Liveliness, QosDuration, QosProfile, Reliability};
pub use reader::{BagMessage, BagReader, Messages, ReadOptions, TopicInfo, DEFAULT_MAX_CHUNK_SIZE};
pub use writer::{BagWriter, Compression, TopicId, WriterOptions};
