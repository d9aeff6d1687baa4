// Connects Foxglove's @foxglove/ws-protocol client to an auv-edge live server, subscribes to
// the topics named, decodes every message with the advertised schema (protobufjs from the
// FileDescriptorSet, JSON.parse for json) and prints one JSON summary on stdout.
//   node client.mjs ws://127.0.0.1:PORT SECONDS TOPIC...
import wsProtocol from "@foxglove/ws-protocol";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, secondsText, ...topics] = process.argv.slice(2);
const seconds = Number(secondsText);
const out = { url, serverInfo: null, channels: {}, counts: {}, bytes: {}, times: {}, first: {},
  errors: [], status: [] };
const subscriptions = new Map(); // subscription id -> { topic, decode: (DataView) => object }

function protoDecoder(ch) {
  const bytes = Uint8Array.from(atob(ch.schema), (c) => c.charCodeAt(0));
  const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(bytes));
  const type = root.lookupType(ch.schemaName);
  return (view) => {
    const msg = type.decode(new Uint8Array(view.buffer, view.byteOffset, view.byteLength));
    return type.toObject(msg, { longs: Number, bytes: Array });
  };
}

// foxglove-sdk 0.30 answers only "foxglove.sdk.v1"; ws-protocol 0.8 offers
// "foxglove.websocket.v1": offer both, as the Foxglove app does
const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
client.on("error", (e) => out.errors.push(`error: ${e?.message ?? e}`));
client.on("serverInfo", (info) => { out.serverInfo = info; });
client.on("status", (s) => out.status.push(s));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    out.channels[ch.topic] = { encoding: ch.encoding, schemaName: ch.schemaName,
      schemaEncoding: ch.schemaEncoding };
    if (!topics.includes(ch.topic)) continue;
    try {
      const decode = ch.encoding === "protobuf" ? protoDecoder(ch)
        : (view) => JSON.parse(new TextDecoder().decode(view));
      subscriptions.set(client.subscribe(ch.id), { topic: ch.topic, decode });
    } catch (e) {
      out.errors.push(`schema ${ch.topic}: ${e.message}`);
    }
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const { topic, decode } = subscriptions.get(subscriptionId);
  if (!(data instanceof DataView)) out.errors.push(`${topic}: payload is not a DataView`);
  try {
    const obj = decode(data);
    out.counts[topic] = (out.counts[topic] ?? 0) + 1;
    out.bytes[topic] = (out.bytes[topic] ?? 0) + data.byteLength;
    (out.times[topic] ??= []).push(Date.now() / 1000);
    if (!(topic in out.first)) {
      const summary = { ...obj };
      if (summary.data) summary.data = { bytes: summary.data.length };
      out.first[topic] = summary;
    }
  } catch (e) {
    out.errors.push(`decode ${topic}: ${e.message}`);
  }
});
setTimeout(() => {
  client.close();
  console.log(JSON.stringify(out));
  process.exit(out.errors.length ? 1 : 0);
}, seconds * 1000);
