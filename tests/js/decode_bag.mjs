// Decode an MCAP bag with Foxglove's own readers (@mcap/core, @foxglove/rosmsg,
// @foxglove/rosmsg2-serialization): one JSON line per message of the given topics.
//   node decode_bag.mjs BAG.mcap TOPIC...
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const [file, ...topics] = process.argv.slice(2);
const handle = await open(file, "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, size) => {
    const buffer = new Uint8Array(Number(size));
    await handle.read(buffer, 0, Number(size), Number(offset));
    return buffer;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
});
const decoders = new Map();
for (const [id, channel] of reader.channelsById) {
  const schema = reader.schemasById.get(channel.schemaId);
  if (schema.encoding !== "ros2msg" || channel.messageEncoding !== "cdr") {
    throw new Error(`${channel.topic}: ${schema.encoding}/${channel.messageEncoding}`);
  }
  const definitions = parse(new TextDecoder().decode(schema.data), { ros2: true });
  decoders.set(id, { topic: channel.topic, reader: new MessageReader(definitions) });
}
const plain = (_key, value) =>
  typeof value === "bigint" ? value.toString()
    : ArrayBuffer.isView(value) ? Array.from(value) : value;
for await (const record of reader.readMessages({ topics })) {
  const { topic, reader: messageReader } = decoders.get(record.channelId);
  const message = messageReader.readMessage(record.data);
  process.stdout.write(JSON.stringify(
    { topic, log_time: record.logTime.toString(), message }, plain) + "\n");
}
await handle.close();
