// The official Foxglove WebSocket client (@foxglove/ws-protocol) against `hssv serve`, driven
// by tests/it/foxglove.rs. It checks that a bad token and a client without the subprotocol are
// refused, then connects with FOXGLOVE_TOKEN, lists the channels, subscribes to the current
// run's set and to each advertised run's /sample, prints "ready", and counts what arrives
// until the server says the run ended (then a quiet second). CDR channels are decoded with
// their advertised ros2msg schema by Foxglove's own parser and deserializer (@foxglove/rosmsg,
// @foxglove/rosmsg2-serialization, what the Foxglove app uses), JSON ones parsed. Prints one
// JSON line last.
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const url = process.env.FOXGLOVE_URL;
const token = process.env.FOXGLOVE_TOKEN;
const deadline = Date.now() + Number(process.env.DEADLINE_MS || 60000);
const decoder = new TextDecoder();

/** The HTTP status of a refused upgrade (or "open" if it was accepted). */
function refusal(wsUrl, protocols) {
  return new Promise((resolve) => {
    const ws = new WebSocket(wsUrl, protocols);
    ws.on("unexpected-response", (_req, res) => resolve(res.statusCode));
    ws.on("open", () => {
      ws.close();
      resolve("open");
    });
    ws.on("error", (e) => resolve(String(e)));
  });
}

const out = {
  bad_token: await refusal(`${url}?token=hssv_not_a_token`, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]),
  no_subprotocol: await refusal(`${url}?token=${token}`, []),
  subprotocol: null,
  server_info: null,
  topics: [],
  unadvertised: [],
  counts: {},
  statuses: [],
  log_time_ok: true,
  log_time_errors: [],
  first_sample: null,
  first_event: null,
  encodings: {},
  decode_errors: [],
};

const ws = new WebSocket(`${url}?token=${token}`, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const channels = new Map(); // id -> channel
const readers = new Map(); // channel id -> decode(bytes)
const subs = new Map(); // subscription id -> topic
let ready = false;
let ended = null;
let lastMessage = Date.now();

function subscribe(ch) {
  const id = client.subscribe(ch.id);
  subs.set(id, { topic: ch.topic, channel: ch.id });
  out.counts[ch.topic] = 0;
}

client.on("open", () => {
  out.subprotocol = ws.protocol;
});
client.on("serverInfo", (info) => {
  out.server_info = info;
});
client.on("advertise", (list) => {
  for (const ch of list) {
    channels.set(ch.id, ch);
    out.topics.push(ch.topic);
    out.encodings[ch.topic] = `${ch.encoding}/${ch.schemaEncoding}`;
    if (ch.encoding === "cdr" && ch.schemaEncoding === "ros2msg") {
      const reader = new MessageReader(parse(ch.schema, { ros2: true }));
      readers.set(ch.id, (data) => reader.readMessage(data));
    } else {
      readers.set(ch.id, (data) => JSON.parse(decoder.decode(data)));
    }
    if (ch.topic.startsWith("/current/") || /^\/run\/\d+\/sample$/.test(ch.topic)) {
      subscribe(ch);
    }
  }
  if (!ready && [...subs.values()].filter((s) => s.topic.startsWith("/current/")).length === 3) {
    ready = true;
    console.log("ready");
  }
});
client.on("unadvertise", (ids) => {
  for (const id of ids) out.unadvertised.push(channels.get(id)?.topic ?? id);
});
client.on("status", (s) => {
  out.statuses.push(s);
  if (/^run \d+ ended/.test(s.message)) ended = Date.now();
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  lastMessage = Date.now();
  const { topic, channel } = subs.get(subscriptionId);
  out.counts[topic] = (out.counts[topic] ?? 0) + 1;
  // Wall clock: within a minute of now, in ns since the epoch.
  const ms = Number(timestamp / 1000000n);
  if (Math.abs(ms - Date.now()) > 60000) {
    out.log_time_ok = false;
    if (out.log_time_errors.length < 3) out.log_time_errors.push(`${topic}: ${timestamp}`);
  }
  let body;
  try {
    body = readers.get(channel)(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  } catch (e) {
    if (out.decode_errors.length < 3) out.decode_errors.push(`${topic}: ${e}`);
    return;
  }
  if (topic === "/current/sample" && !out.first_sample) out.first_sample = body;
  if (topic === "/current/events" && !out.first_event) out.first_event = body;
});
client.on("error", (e) => out.statuses.push({ level: 2, message: `client error: ${e}` }));

await new Promise((resolve) => {
  const tick = setInterval(() => {
    const quiet = ended !== null && Date.now() - Math.max(ended, lastMessage) > 1000;
    if (quiet || Date.now() > deadline) {
      clearInterval(tick);
      resolve();
    }
  }, 50);
});
out.timed_out = ended === null;
client.close();
console.log(JSON.stringify(out));
process.exit(0);
