// A Foxglove WebSocket client that is not turretd's: @foxglove/ws-protocol (the library
// Foxglove's own app speaks the protocol with) over the `ws` package. Connects to the
// daemon's live server, lists the advertised channels and their schemas, subscribes to the
// topics named on the command line for a while, decodes each message as JSON and prints one
// JSON summary (tests/test_foxglove.py).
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
  out.messages[topic] = (out.messages[topic] || 0) + 1;
  if (!(topic in out.first)) {
    try {
      out.first[topic] = JSON.parse(decoder.decode(data));
    } catch (e) {
      out.errors.push(`${topic}: not JSON`);
    }
  }
});
setTimeout(() => {
  client.close();
  console.log(JSON.stringify(out));
  process.exit(0);
}, Number(seconds) * 1000);
