// Opens an MCAP file with Foxglove's @mcap/core indexed reader and decodes every message
// with the schema embedded in the file (protobufjs from the FileDescriptorSet, JSON.parse
// for json). Prints one JSON summary on stdout; exit status 1 when anything fails to decode.
//
//   node verify.mjs FILE.mcap [--keep TOPIC]...
//
// --keep TOPIC: every decoded message of TOPIC in "all:TOPIC" (its log time in ns as a
// string, and the whole decoded object), not only the first one's summary.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const path = process.argv[2];
if (!path) {
  console.error("usage: node verify.mjs FILE.mcap [--keep TOPIC]...");
  process.exit(2);
}
const keep = new Set();
for (let i = 3; i < process.argv.length; i += 2) {
  if (process.argv[i] !== "--keep" || i + 1 >= process.argv.length) {
    console.error(`unknown argument ${process.argv[i]}`);
    process.exit(2);
  }
  keep.add(process.argv[i + 1]);
}

const handle = await open(path, "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    const { bytesRead } = await handle.read(buf, 0, Number(length), Number(offset));
    if (bytesRead !== Number(length)) throw new Error(`short read at ${offset}`);
    return buf;
  },
};

const summary = { file: path, schemas: [], channels: [], messages: {}, decoded: {}, errors: [] };
try {
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
  });
  summary.indexed = true;
  summary.chunks = reader.chunkIndexes.length;
  summary.statisticsMessageCount = Number(reader.statistics?.messageCount ?? -1n);
  const decoders = new Map(); // channel id -> (bytes) => object
  for (const s of reader.schemasById.values()) {
    summary.schemas.push({ id: s.id, name: s.name, encoding: s.encoding, bytes: s.data.length });
  }
  for (const ch of reader.channelsById.values()) {
    const schema = reader.schemasById.get(ch.schemaId);
    summary.channels.push({
      id: ch.id, topic: ch.topic, messageEncoding: ch.messageEncoding, schema: schema?.name,
    });
    if (ch.messageEncoding === "protobuf" && schema?.encoding === "protobuf") {
      const fds = descriptor.FileDescriptorSet.decode(schema.data);
      const root = protobuf.Root.fromDescriptor(fds);
      const type = root.lookupType(schema.name);
      decoders.set(ch.id, (bytes) => type.toObject(type.decode(bytes), { longs: Number }));
    } else if (ch.messageEncoding === "json") {
      const text = new TextDecoder();
      decoders.set(ch.id, (bytes) => JSON.parse(text.decode(bytes)));
    }
  }
  for await (const msg of reader.readMessages({ validateCrcs: true })) {
    const ch = reader.channelsById.get(msg.channelId);
    const topic = ch.topic;
    summary.messages[topic] = (summary.messages[topic] ?? 0) + 1;
    const decode = decoders.get(msg.channelId);
    if (!decode) {
      summary.errors.push(`${topic}: no decoder for ${ch.messageEncoding}`);
      continue;
    }
    try {
      const obj = decode(msg.data);
      summary.decoded[topic] = (summary.decoded[topic] ?? 0) + 1;
      if (!summary[`first:${topic}`]) summary[`first:${topic}`] = describe(obj);
      if (keep.has(topic)) {
        (summary[`all:${topic}`] ??= []).push({ logTime: String(msg.logTime), message: obj });
      }
    } catch (err) {
      summary.errors.push(`${topic}: ${err.message}`);
    }
  }
} catch (err) {
  summary.indexed = false;
  summary.errors.push(`open: ${err.message}`);
} finally {
  await handle.close();
}

// a small, printable view of a decoded message: scalars, lengths of byte and number arrays
function describe(obj) {
  const out = {};
  for (const [k, v] of Object.entries(obj)) {
    if (v instanceof Uint8Array) out[k] = { bytes: v.length };
    else if (Array.isArray(v)) out[k] = v.length <= 12 ? v : { length: v.length };
    else if (v !== null && typeof v === "object") out[k] = describe(v);
    else out[k] = v;
  }
  return out;
}

console.log(JSON.stringify(summary));
process.exit(summary.errors.length ? 1 : 0);
