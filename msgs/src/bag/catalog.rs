//! Schemas and channels of one MCAP file, as its records define them. A record may be repeated
//! (in every chunk that needs it, and in the summary) but must then be identical.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::records::{self, MessageHeader};

/// A schema record.
#[derive(Debug, PartialEq, Eq)]
pub(crate) struct SchemaInfo {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel record with its schema resolved.
#[derive(Debug, PartialEq, Eq)]
pub(crate) struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    pub schema_id: u16,
    pub schema: Option<Arc<SchemaInfo>>,
}

/// Schemas and channels seen so far. A redefinition must repeat the first one exactly.
#[derive(Clone, Default)]
pub(crate) struct Catalog {
    pub schemas: BTreeMap<u16, Arc<SchemaInfo>>,
    pub channels: BTreeMap<u16, Arc<ChannelInfo>>,
}

impl Catalog {
    pub fn add_schema(&mut self, schema: records::Schema) -> Result<(), String> {
        if schema.id == 0 {
            return Err("schema with the reserved id 0".into());
        }
        let info = SchemaInfo { name: schema.name, encoding: schema.encoding, data: schema.data };
        match self.schemas.get(&schema.id) {
            Some(known) if **known != info => Err(format!("schema {} redefined with different content", schema.id)),
            Some(_) => Ok(()),
            None => {
                self.schemas.insert(schema.id, Arc::new(info));
                Ok(())
            }
        }
    }

    pub fn add_channel(&mut self, channel: records::Channel) -> Result<(), String> {
        let schema = match channel.schema_id {
            0 => None,
            id => Some(self.schemas.get(&id).cloned().ok_or_else(|| {
                format!("channel {} (`{}`) refers to unknown schema {id}", channel.id, channel.topic)
            })?),
        };
        let info = ChannelInfo {
            id: channel.id,
            topic: channel.topic,
            message_encoding: channel.message_encoding,
            metadata: channel.metadata,
            schema_id: channel.schema_id,
            schema,
        };
        match self.channels.get(&channel.id) {
            Some(known) if **known != info => Err(format!("channel {} redefined with different content", channel.id)),
            Some(_) => Ok(()),
            None => {
                self.channels.insert(channel.id, Arc::new(info));
                Ok(())
            }
        }
    }

    pub fn channel(&self, header: &MessageHeader) -> Result<&Arc<ChannelInfo>, String> {
        self.channels.get(&header.channel_id).ok_or_else(|| format!("message on unknown channel {}", header.channel_id))
    }
}
