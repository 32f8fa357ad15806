// Foxglove live, read by Foxglove's own client library (npm @foxglove/ws-protocol, over the
// `ws` WebSocket): connect, take serverInfo and advertise, subscribe to every channel, decode
// each message as the JSON its channel says, and write one JSON object when SECONDS are up:
// {"serverInfo": …, "channels": [...], "messages": {topic: [{"t": ns, "recv": ns, "data": …}]}}.
// Usage: node foxglove_client.cjs ws://HOST:PORT SECONDS OUT (the JSON goes to the file OUT:
// process.exit would cut a large write to a pipe).
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const fs = require("fs");
const [url, seconds, file] = [process.argv[2], Number(process.argv[3]), process.argv[4]];
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const out = { serverInfo: null, protocol: null, channels: [], messages: {} };
const bySub = new Map();
const decoder = new TextDecoder();

client.on("open", () => { out.protocol = ws.protocol; });
client.on("serverInfo", (info) => { out.serverInfo = info; });
client.on("advertise", (channels) => {
  for (const ch of channels) {
    out.channels.push(ch);
    bySub.set(client.subscribe(ch.id), ch);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = bySub.get(subscriptionId);
  if (!ch) return;
  const text = decoder.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  (out.messages[ch.topic] ??= []).push({
    t: Number(timestamp), recv: Date.now() * 1e6, data: JSON.parse(text),
  });
});
client.on("error", (e) => { console.error(`foxglove client: ${e}`); });
setTimeout(() => {
  fs.writeFileSync(file, JSON.stringify(out));
  process.exit(0);
}, seconds * 1000);
