// Independent read of a crs_mujoco MCAP log with the TypeScript MCAP library that Foxglove uses.
const fs = require("fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");
const protobuf = require("protobufjs");
require("protobufjs/ext/descriptor");
const descriptor = require("protobufjs/ext/descriptor");

async function main(path) {
  const decompressHandlers = await loadDecompressHandlers();
  const handle = await fs.promises.open(path, "r");
  const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle), decompressHandlers });
  const types = {};
  for (const [id, ch] of reader.channelsById) {
    const schema = reader.schemasById.get(ch.schemaId);
    if (ch.messageEncoding === "protobuf") {
      const fds = descriptor.FileDescriptorSet.decode(schema.data);
      const root = protobuf.Root.fromDescriptor(fds);
      types[id] = { topic: ch.topic, name: schema.name, type: root.lookupType(schema.name) };
    } else {
      types[id] = { topic: ch.topic, name: schema.name, json: true, schemaEncoding: schema.encoding };
    }
  }
  let count = 0, last = -1n, backwards = 0;
  const perTopic = {};
  let firstTf = null, firstMetrics = null, sceneEntities = 0;
  for await (const msg of reader.readMessages()) {
    count++;
    if (msg.logTime < last) backwards++;
    last = msg.logTime;
    const t = types[msg.channelId];
    perTopic[t.topic] = (perTopic[t.topic] || 0) + 1;
    if (t.json) {
      const m = JSON.parse(new TextDecoder().decode(msg.data));
      if (!firstMetrics) firstMetrics = m;
    } else {
      const m = t.type.toObject(t.type.decode(msg.data), { defaults: true });
      if (t.topic === "/tf" && !firstTf) firstTf = m.transforms.map(x => [x.child_frame_id ?? x.childFrameId, x.translation.x, x.translation.y]);
      if (t.topic === "/scene") sceneEntities += m.entities.length;
    }
  }
  await handle.close();
  // the streaming reader, record by record, CRCs validated
  const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  stream.append(fs.readFileSync(path));
  let records = 0, streamMessages = 0;
  for (let r; (r = stream.nextRecord()); ) { records++; if (r.type === "Message") streamMessages++; }
  const out = {
    file: path, messages: count, streamMessages, records, backwards, perTopic,
    schemas: Object.fromEntries(Object.values(types).map(t => [t.topic, t.name])),
    attachments: reader.attachmentIndexes.map(a => [a.name, a.mediaType]),
    metadataIndexes: reader.metadataIndexes.map(m => m.name),
    firstTf, firstMetricsPursuer0: firstMetrics && firstMetrics.pursuer_0, sceneEntities,
    streamDone: stream.done(),
  };
  console.log(JSON.stringify(out, (k, v) => typeof v === "bigint" ? v.toString() : v, 1));
}
main(process.argv[2]).catch(e => { console.error("FAILED:", e); process.exit(1); });
