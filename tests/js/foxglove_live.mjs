// A Foxglove WebSocket client that is not turretd's: @foxglove/ws-protocol (the library
// Foxglove's own app speaks the protocol with) over the `ws` package. Connects to the
// daemon's live server, lists the advertised channels and their schemas, subscribes to the
// topics named on the command line, decodes each message as JSON and prints one JSON summary
// (tests/test_service_e2e.py). It counts each topic's messages over SECONDS from its first
// one, and stays (at most 30 s) until the last topic named has had a message too (an event
// the test causes meanwhile).
//   node foxglove_live.mjs ws://127.0.0.1:8765 SECONDS /turret/az/state /turret/events ...
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, seconds, ...topics] = process.argv.slice(2);
// foxglove-sdk 0.30 serves the protocol as "foxglove.sdk.v1" (the same messages); older servers as
// FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.websocket.v1". Offer both, as the Foxglove app does.
const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const out = { serverInfo: null, channels: {}, messages: {}, first: {}, errors: [] };
const bySub = new Map();
const firstAt = {};
const started = Date.now();
const last = topics[topics.length - 1];
const decoder = new TextDecoder();

client.on("serverInfo", (info) => { out.serverInfo = { name: info.name, capabilities: info.capabilities }; });
client.on("error", (err) => { out.errors.push(String(err)); });
client.on("advertise", (channels) => {
  for (const ch of channels) {
    let schemaOk = false;
    try { schemaOk = JSON.parse(ch.schema).type === "object"; } catch (e) { schemaOk = false; }
    out.channels[ch.topic] = { encoding: ch.encoding, schemaName: ch.schemaName,
                               schemaEncoding: ch.schemaEncoding, schemaIsJsonObject: schemaOk };
    if (topics.includes(ch.topic)) {
      bySub.set(client.subscribe(ch.id), ch.topic);
    }
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = bySub.get(subscriptionId);
  const now = Date.now();
  if (!(topic in firstAt)) firstAt[topic] = now;
  if (now - firstAt[topic] <= Number(seconds) * 1000) out.messages[topic] = (out.messages[topic] || 0) + 1;
  if (!(topic in out.first)) {
    try {
      out.first[topic] = JSON.parse(decoder.decode(data));
    } catch (e) {
      out.errors.push(`${topic}: not JSON`);
    }
  }
});
const timer = setInterval(() => {
  const now = Date.now();
  const counted = topics.every((t) => t in firstAt && now - firstAt[t] > Number(seconds) * 1000 || t === last && t in firstAt);
  if (counted || now - started > 30000) {
    clearInterval(timer);
    client.close();
    console.log(JSON.stringify(out));
    process.exit(0);
  }
}, 100);
