// Foxglove's own WebSocket client (@foxglove/ws-protocol) watching a delaytrack
// live view, for tests/test_live_view.py.
//
//   node watch.cjs '{"url": "ws://127.0.0.1:8765", "seconds": 3, "out": "result.json", "hostile": false}'
//
// It subscribes to every advertised channel and decodes each message by the
// channel's schema: protobuf (a FileDescriptorSet, read with protobufjs) or
// JSON (checked against the JSON schema's required fields and types). With
// "hostile" it also tries what a read-only view must refuse: advertising a
// channel and publishing on it, getting and setting parameters, calling a
// service. With "count_only" it counts the messages without decoding them
// (bench/live_view_tick.py's many clients). It writes what it saw to "out"
// as JSON.
"use strict";
const fs = require("fs");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");
const { FoxgloveClient } = require("@foxglove/ws-protocol");

const args = JSON.parse(process.argv[2]);
const keep = new Set(args.keep || ["/pose", "/values", "/reference_path", "/log"]);
const result = {
  serverInfo: null,
  channels: [],
  counts: {},
  errors: [],
  statuses: [],
  messages: {},
  first: {},
  closed: null,
};
const decoders = new Map(); // subscription id -> {topic, decode}

function jsonDecoder(schemaText) {
  const schema = JSON.parse(schemaText);
  const required = schema.required || [];
  return (bytes) => {
    const value = JSON.parse(Buffer.from(bytes).toString("utf8"));
    for (const key of required) {
      if (!(key in value)) throw new Error(`missing ${key}`);
      const types = [].concat(schema.properties[key].type);
      const type = value[key] === null ? "null" : typeof value[key];
      if (!types.includes(type)) throw new Error(`${key} is ${type}, not ${types}`);
    }
    return value;
  };
}

function protobufDecoder(schemaName, schemaBase64) {
  const set = descriptor.FileDescriptorSet.decode(Buffer.from(schemaBase64, "base64"));
  const root = protobuf.Root.fromDescriptor(set);
  const type = root.lookupType(schemaName);
  return (bytes) => {
    const message = type.decode(bytes);
    const problem = type.verify(message);
    if (problem) throw new Error(problem);
    return type.toObject(message, { longs: Number, enums: String, defaults: true });
  };
}

function decoderFor(channel) {
  if (channel.encoding === "json" && channel.schemaEncoding === "jsonschema") return jsonDecoder(channel.schema);
  if (channel.encoding === "protobuf" && channel.schemaEncoding === "protobuf") {
    return protobufDecoder(channel.schemaName, channel.schema);
  }
  throw new Error(`no decoder for ${channel.encoding} / ${channel.schemaEncoding}`);
}

const ws = new WebSocket(args.url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
let nextSubscription = 0;
client.on("error", (e) => result.errors.push(`client: ${e && e.message ? e.message : e}`));
client.on("serverInfo", (info) => {
  result.serverInfo = info;
  if (args.hostile) {
    try {
      const id = client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "Twist" });
      client.sendMessage(id, new TextEncoder().encode('{"linear": {"x": 1}}'));
      client.getParameters(["rate"], "get");
      client.setParameters([{ name: "rate", value: 1000 }], "set");
      client.sendServiceCallRequest({ serviceId: 1, callId: 1, encoding: "json", data: new DataView(new ArrayBuffer(2)) });
    } catch (e) {
      result.errors.push(`hostile send: ${e.message}`);
    }
  }
});
client.on("status", (s) => result.statuses.push(s));
client.on("advertise", (channels) => {
  for (const channel of channels) {
    result.channels.push({ id: channel.id, topic: channel.topic, encoding: channel.encoding, schemaName: channel.schemaName });
    let decode;
    try {
      decode = decoderFor(channel);
    } catch (e) {
      result.errors.push(`${channel.topic}: schema: ${e.message}`);
      continue;
    }
    const id = client.subscribe(channel.id);
    nextSubscription = Math.max(nextSubscription, id + 1);
    decoders.set(id, { topic: channel.topic, decode });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const entry = decoders.get(subscriptionId);
  if (!entry) return;
  if (args.count_only) {
    result.counts[entry.topic] = (result.counts[entry.topic] || 0) + 1;
    return;
  }
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  let value;
  try {
    value = entry.decode(bytes);
  } catch (e) {
    result.errors.push(`${entry.topic}: decode: ${e.message}`);
    return;
  }
  result.counts[entry.topic] = (result.counts[entry.topic] || 0) + 1;
  if (!(entry.topic in result.first)) result.first[entry.topic] = Date.now() / 1000;
  if (keep.has(entry.topic)) {
    (result.messages[entry.topic] = result.messages[entry.topic] || []).push({ timestamp: timestamp.toString(), value });
  }
});
ws.on("close", (code, reason) => {
  result.closed = { code, reason: reason.toString() };
});

const started = Date.now() / 1000;
setTimeout(() => {
  result.started = started;
  fs.writeFileSync(args.out, JSON.stringify(result));
  client.close();
  process.exit(0);
}, args.seconds * 1000);
