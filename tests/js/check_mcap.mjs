// Opens an MCAP file the way Foxglove / Lichtblick do and says whether they would show it.
//
//   node tests/js/check_mcap.mjs FILE.mcap
//
// Reads with @mcap/core (McapIndexedReader; McapStreamReader for a file without a summary,
// as a killed writer leaves it), ZSTD chunks decompressed with @lichtblick/wasm-zstd, the
// versions Lichtblick's packages/mcap-support pins. Every channel goes through a port of
// Lichtblick's parseChannel (its "json" branch) and parseJsonSchema; every message is
// decoded with the resulting deserializer (JSON.parse + postprocessValue).
// Prints a JSON summary on stdout; exit status 1 if a channel is rejected or a message does
// not decode, 2 if the file cannot be read at all.

import { readFile } from "node:fs/promises";

import base64 from "@protobufjs/base64";
import zstd from "@lichtblick/wasm-zstd";
import mcap from "@mcap/core"; // CommonJS packages: default import, then destructure

const { McapIndexedReader, McapStreamReader } = mcap;

// ---------------------------------------------------------------------------------------------
// Port of parseJsonSchema from Lichtblick, MPL-2.0:
//   https://github.com/Lichtblick-Suite/lichtblick/blob/9554e1e429c2c6409d4ea44d2f0e3082049f82ab/packages/mcap-support/src/parseJsonSchema.ts
//   (repository HEAD 9554e1e4, 2025-03-21; the file last changed in c1532c0498988531ea45afab908575e7a661c605)
// Foxglove Studio's packages/mcap-support/src/parseJsonSchema.ts is the same function (Lichtblick
// forked it). Only the TypeScript types are removed; the logic and error messages are unchanged.
// ---------------------------------------------------------------------------------------------
export function parseJsonSchema(rootJsonSchema, rootTypeName) {
  const datatypes = new Map();

  function addFieldsRecursive(schema, typeName, keyPath) {
    let postprocessObject = (value) => value;
    const fields = [];
    if (schema.type !== "object") {
      throw new Error(
        `Expected "type": "object" for schema ${typeName}, got ${JSON.stringify(schema.type)}`,
      );
    }
    const properties = schema.properties ?? {};
    for (const [fieldName, fieldSchema] of Object.entries(properties)) {
      if (Array.isArray(fieldSchema.oneOf)) {
        if (fieldSchema.oneOf.every((alternative) => typeof alternative.const === "number")) {
          for (const alternative of fieldSchema.oneOf) {
            fields.push({
              name: alternative.title,
              type: "uint32",
              isConstant: true,
              value: alternative.const,
            });
          }
          fields.push({ name: fieldName, type: "uint32" });
          continue;
        } else {
          throw new Error(
            `Unsupported type for ${keyPath
              .concat(fieldName)
              .join(".")}: oneOf alternatives must have number values`,
          );
        }
      }
      switch (fieldSchema.type) {
        case "boolean":
          fields.push({ name: fieldName, type: "bool" });
          break;
        case "string":
          switch (fieldSchema.contentEncoding) {
            case undefined:
              fields.push({ name: fieldName, type: "string" });
              break;
            case "base64": {
              fields.push({ name: fieldName, type: "uint8", isArray: true });
              const prevPostprocess = postprocessObject;
              postprocessObject = (value) => {
                const str = value[fieldName];
                if (typeof str === "string") {
                  const decoded = new Uint8Array(base64.length(str));
                  if (base64.decode(str, decoded, 0) !== decoded.byteLength) {
                    throw new Error(
                      `Failed to decode base64 data for ${keyPath.concat(fieldName).join(".")}`,
                    );
                  }
                  value[fieldName] = decoded;
                }
                return prevPostprocess(value);
              };
              break;
            }
            default:
              throw new Error(
                `Unsupported contentEncoding ${JSON.stringify(
                  fieldSchema.contentEncoding,
                )} in ${keyPath.concat(fieldName).join(".")}`,
              );
          }
          break;
        case "number":
          fields.push({ name: fieldName, type: "float64" });
          break;
        case "integer":
          fields.push({
            name: fieldName,
            type:
              (typeof fieldSchema.minimum === "number" && fieldSchema.minimum >= 0) ||
              (typeof fieldSchema.exclusiveMinimum === "number" &&
                fieldSchema.exclusiveMinimum >= 0)
                ? "uint32"
                : "int32",
          });
          break;
        case "object": {
          const nestedTypeName = `${typeName}.${fieldName}`;
          const postprocessNestedObject = addFieldsRecursive(
            fieldSchema,
            nestedTypeName,
            keyPath.concat(fieldName),
          );
          const prevPostprocess = postprocessObject;
          postprocessObject = (value) => {
            const fieldValue = value[fieldName];
            if (fieldValue != undefined && typeof fieldValue === "object") {
              value[fieldName] = postprocessNestedObject(fieldValue);
            }
            return prevPostprocess(value);
          };
          fields.push({ name: fieldName, type: nestedTypeName, isComplex: true });
          break;
        }
        case "array": {
          const itemSchema = fieldSchema.items;
          switch (itemSchema.type) {
            case "boolean":
              fields.push({ name: fieldName, type: "bool", isArray: true });
              break;
            case "string":
              if (itemSchema.contentEncoding != undefined) {
                throw new Error(
                  `Unsupported contentEncoding ${JSON.stringify(
                    itemSchema.contentEncoding,
                  )} for array item ${keyPath.concat(fieldName).join(".")}`,
                );
              }
              fields.push({ name: fieldName, type: "string", isArray: true });
              break;
            case "number":
              fields.push({ name: fieldName, type: "float64", isArray: true });
              break;
            case "integer":
              fields.push({
                name: fieldName,
                type:
                  (typeof itemSchema.minimum === "number" && itemSchema.minimum >= 0) ||
                  (typeof itemSchema.exclusiveMinimum === "number" &&
                    itemSchema.exclusiveMinimum >= 0)
                    ? "uint32"
                    : "int32",
                isArray: true,
              });
              break;
            case "object": {
              const nestedTypeName = `${typeName}.${fieldName}`;
              const postprocessArrayItem = addFieldsRecursive(
                fieldSchema.items,
                nestedTypeName,
                keyPath.concat(fieldName),
              );
              const prevPostprocess = postprocessObject;
              postprocessObject = (value) => {
                const arr = value[fieldName];
                if (Array.isArray(arr)) {
                  value[fieldName] = arr.map(postprocessArrayItem);
                }
                return prevPostprocess(value);
              };
              fields.push({
                name: fieldName,
                type: nestedTypeName,
                isComplex: true,
                isArray: true,
              });
              break;
            }
            default:
              throw new Error(
                `Unsupported type ${JSON.stringify(itemSchema.type)} for array item ${keyPath
                  .concat(fieldName)
                  .join(".")}`,
              );
          }
          break;
        }
        case "null":
        default:
          throw new Error(
            `Unsupported type ${JSON.stringify(fieldSchema.type)} for ${keyPath
              .concat(fieldName)
              .join(".")}`,
          );
      }
    }
    datatypes.set(typeName, { definitions: fields });
    return postprocessObject;
  }

  const postprocessValue = addFieldsRecursive(rootJsonSchema, rootTypeName, []);
  return { datatypes, postprocessValue };
}

// The "json" branch of Lichtblick's parseChannel (same commit,
// packages/mcap-support/src/parseChannel.ts): how a json channel's schema is taken.
function parseJsonChannel(channel) {
  if (channel.messageEncoding !== "json") {
    throw new Error(`message encoding ${channel.messageEncoding}: this check covers "json" only`);
  }
  if (channel.schema != undefined && channel.schema.encoding !== "jsonschema") {
    throw new Error(
      `Message encoding ${channel.messageEncoding} with schema encoding '${channel.schema.encoding}' is not supported (expected jsonschema or no schema)`,
    );
  }
  const textDecoder = new TextDecoder();
  let datatypes = new Map();
  let deserialize = (data) => JSON.parse(textDecoder.decode(data));
  if (channel.schema != undefined) {
    const schema =
      channel.schema.data.length > 0 ? JSON.parse(textDecoder.decode(channel.schema.data)) : undefined;
    if (schema != undefined) {
      if (typeof schema !== "object") {
        throw new Error(`Invalid schema, expected JSON object, got ${typeof schema}`);
      }
      const { datatypes: parsedDatatypes, postprocessValue } = parseJsonSchema(schema, channel.schema.name);
      datatypes = parsedDatatypes;
      deserialize = (data) => postprocessValue(JSON.parse(textDecoder.decode(data)));
    }
  }
  return { deserialize, datatypes };
}

// ---------------------------------------------------------------------------------------------

async function decompressHandlers() {
  await zstd.isLoaded; // as Lichtblick's loadDecompressHandlers (decompressHandlers.ts)
  return {
    zstd: (buffer, decompressedSize) => new Uint8Array(zstd.decompress(buffer, Number(decompressedSize))),
  };
}

async function readIndexed(bytes, handlers) {
  const readable = {
    size: async () => BigInt(bytes.byteLength),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: handlers });
  const channels = new Map();
  for (const [id, ch] of reader.channelsById) {
    channels.set(id, { ...ch, schema: reader.schemasById.get(ch.schemaId) });
  }
  async function* messages() {
    yield* reader.readMessages({ validateCrcs: true });
  }
  const counts = reader.statistics?.channelMessageCounts;
  return { reader: "McapIndexedReader", header: reader.header, channels, messages, summaryCounts: counts };
}

function readStream(bytes, handlers) {
  const stream = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  stream.append(bytes);
  const schemas = new Map();
  const channels = new Map();
  const msgs = [];
  let header;
  let record;
  let torn = null;
  try {
    while ((record = stream.nextRecord()) != undefined) {
      if (record.type === "Header") header = record;
      else if (record.type === "Schema") schemas.set(record.id, record);
      else if (record.type === "Channel") channels.set(record.id, { ...record, schema: schemas.get(record.schemaId) });
      else if (record.type === "Message") msgs.push(record);
    }
    if (!stream.done()) torn = "truncated file (no footer)";
  } catch (err) {
    torn = String(err?.message ?? err);
  }
  async function* messages() {
    yield* msgs;
  }
  return { reader: "McapStreamReader", header, channels, messages, summaryCounts: undefined, torn };
}

async function main() {
  const path = process.argv[2];
  if (path == undefined) {
    console.error("usage: node check_mcap.mjs FILE.mcap");
    process.exit(2);
  }
  const bytes = new Uint8Array(await readFile(path));
  const handlers = await decompressHandlers();
  let file;
  let indexedError = null;
  try {
    file = await readIndexed(bytes, handlers);
  } catch (err) {
    indexedError = String(err?.message ?? err); // as Foxglove: fall back to reading it unindexed
    file = readStream(bytes, handlers);
  }

  const perChannel = new Map();
  for (const [id, ch] of file.channels) {
    const entry = {
      id,
      topic: ch.topic,
      messageEncoding: ch.messageEncoding,
      schemaName: ch.schema?.name ?? null,
      schemaEncoding: ch.schema?.encoding ?? null,
      accepted: false,
      error: null,
      datatypes: null,
      messages: 0,
      decoded: 0,
      decodeErrors: 0,
      firstDecodeError: null,
    };
    try {
      const parsed = parseJsonChannel({
        messageEncoding: ch.messageEncoding,
        schema:
          ch.schema == undefined
            ? undefined
            : { name: ch.schema.name, encoding: ch.schema.encoding, data: ch.schema.data },
      });
      entry.accepted = true;
      entry.datatypes = Object.fromEntries(
        [...parsed.datatypes].map(([name, def]) => [
          name,
          def.definitions.map((f) => `${f.type}${f.isArray ? "[]" : ""} ${f.name}`),
        ]),
      );
      entry.deserialize = parsed.deserialize;
    } catch (err) {
      entry.error = String(err?.message ?? err);
    }
    perChannel.set(id, entry);
  }

  const textDecoder = new TextDecoder();
  let total = 0;
  let unknownChannel = 0;
  for await (const msg of file.messages()) {
    total += 1;
    const entry = perChannel.get(msg.channelId);
    if (entry == undefined) {
      unknownChannel += 1;
      continue;
    }
    entry.messages += 1;
    try {
      JSON.parse(textDecoder.decode(msg.data)); // every message is JSON, whatever its schema
      if (entry.deserialize != undefined) entry.deserialize(msg.data);
      entry.decoded += 1;
    } catch (err) {
      entry.decodeErrors += 1;
      entry.firstDecodeError ??= String(err?.message ?? err);
    }
  }

  const channels = [...perChannel.values()].map(({ deserialize, ...rest }) => ({
    ...rest,
    summaryMessages: file.summaryCounts?.has(rest.id) ? Number(file.summaryCounts.get(rest.id)) : null,
  }));
  channels.sort((a, b) => a.topic.localeCompare(b.topic));
  const ok =
    channels.length > 0 &&
    unknownChannel === 0 &&
    channels.every(
      (c) =>
        c.accepted &&
        c.decodeErrors === 0 &&
        (c.summaryMessages == null || c.summaryMessages === c.messages),
    );
  const summary = {
    file: path,
    reader: file.reader,
    indexedError,
    torn: file.torn ?? null,
    profile: file.header?.profile ?? null,
    library: file.header?.library ?? null,
    messages: total,
    messagesOnUnknownChannels: unknownChannel,
    channels,
    ok,
  };
  process.stdout.write(JSON.stringify(summary, null, 2) + "\n");
  process.exit(ok ? 0 : 1);
}

main().catch((err) => {
  process.stdout.write(JSON.stringify({ ok: false, fatal: String(err?.stack ?? err) }) + "\n");
  process.exit(2);
});
