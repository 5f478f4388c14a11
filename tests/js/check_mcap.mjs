// Reads an MCAP file with @mcap/core (Foxglove's reader) and prints a JSON digest:
// per-topic message counts and schema names, metadata and attachment names,
// and the last message of each topic decoded as JSON. Exits 1 on any read error.
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";

const data = readFileSync(process.argv[2]);
const reader = new McapStreamReader({ validateCrcs: true });
reader.append(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
const schemas = new Map();
const channels = new Map();
const topics = {};
const metadata = [];
const attachments = [];
let footer = false;
let record;
while ((record = reader.nextRecord()) !== undefined) {
  switch (record.type) {
    case "Schema":
      schemas.set(record.id, record);
      break;
    case "Channel":
      channels.set(record.id, record);
      break;
    case "Message": {
      const channel = channels.get(record.channelId);
      const schema = schemas.get(channel.schemaId);
      const entry = (topics[channel.topic] ??= {
        count: 0, schema: schema.name, schemaEncoding: schema.encoding, messageEncoding: channel.messageEncoding,
      });
      entry.count += 1;
      entry.last = JSON.parse(new TextDecoder().decode(record.data));
      break;
    }
    case "Metadata":
      metadata.push({ name: record.name, keys: [...record.metadata.keys()] });
      break;
    case "Attachment":
      attachments.push({ name: record.name, mediaType: record.mediaType, size: record.data.byteLength });
      break;
    case "Footer":
      footer = true;
      break;
  }
}
if (!reader.done()) {
  console.error("MCAP stream ended before its footer");
  process.exit(1);
}
console.log(JSON.stringify({ footer, topics, metadata, attachments }));
