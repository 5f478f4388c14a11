// Reads an MCAP file the way Foxglove does: @mcap/core's McapIndexedReader through the
// file's summary and indexes, chunks decompressed by @mcap/support's handlers. Prints a
// JSON digest: per-topic counts (through the index, and in the statistics record),
// schema names and encodings, chunk compression, metadata and attachment names, the
// last JSON message of each JSON topic, and the problems found in JSON schemas (an
// object without "properties", an array of arrays), which Foxglove's parser rejects.
// Exits 1 on any read error.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

function schemaProblems(node, where, out) {
  if (node === null || typeof node !== "object") return out;
  if (node.type === "object" && (typeof node.properties !== "object" || node.properties === null)) {
    out.push(`${where}: object without properties`);
  }
  if (node.type === "array" && node.items && node.items.type === "array") {
    out.push(`${where}: array of arrays`);
  }
  for (const [key, value] of Object.entries(node.properties ?? {})) schemaProblems(value, `${where}.${key}`, out);
  if (node.items) schemaProblems(node.items, `${where}[]`, out);
  return out;
}

const handle = await open(process.argv[2], "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, length) => {
    const buffer = new Uint8Array(Number(length));
    await handle.read(buffer, 0, Number(length), Number(offset));
    return buffer;
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: await loadDecompressHandlers() });
const topics = {};
const schemaIssues = [];
for (const channel of reader.channelsById.values()) {
  const schema = reader.schemasById.get(channel.schemaId);
  topics[channel.topic] = {
    count: 0,
    statisticsCount: Number(reader.statistics?.channelMessageCounts.get(channel.id) ?? -1n),
    schema: schema?.name ?? "",
    schemaEncoding: schema?.encoding ?? "",
    messageEncoding: channel.messageEncoding,
  };
  if (schema?.encoding === "jsonschema") {
    schemaProblems(JSON.parse(new TextDecoder().decode(schema.data)), schema.name, schemaIssues);
  }
}
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const entry = topics[channel.topic];
  entry.count += 1;
  if (channel.messageEncoding === "json") entry.last = JSON.parse(new TextDecoder().decode(message.data));
}
const metadata = [];
for (const index of reader.metadataIndexes) metadata.push({ name: index.name });
const attachments = reader.attachmentIndexes.map((a) => ({ name: a.name, mediaType: a.mediaType }));
const compression = [...new Set(reader.chunkIndexes.map((c) => c.compression))];
await handle.close();
console.log(
  JSON.stringify({
    footer: true,
    chunks: reader.chunkIndexes.length,
    compression,
    topics,
    metadata,
    attachments,
    schemaIssues: [...new Set(schemaIssues)],
  }),
);
