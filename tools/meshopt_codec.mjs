#!/usr/bin/env node
// meshoptimizer's JavaScript codec (npm `meshoptimizer`, the MeshoptDecoder/MeshoptEncoder
// that web loaders use), for checking the Python `meshopt` package against it.
//
//   node tools/meshopt_codec.mjs < requests.json > results.json
//
// stdin: a JSON array of requests, each one of
//   {"op": "decode", "source": BASE64, "count", "stride", "mode", "filter"}
//   {"op": "encode", "data": BASE64, "count", "stride", "mode", "version"}
//   {"op": "filter", "filter": "OCTAHEDRAL"|"QUATERNION"|"EXPONENTIAL"|"COLOR",
//    "values": [floats], "count", "stride", "bits", "expMode"}
// stdout: a JSON array, one {"ok": BASE64} or {"error": MESSAGE} per request, in order.
'use strict';
import fs from 'fs';
import { MeshoptDecoder } from 'meshoptimizer/decoder';
import { MeshoptEncoder } from 'meshoptimizer/encoder';

const b64 = (bytes) => Buffer.from(bytes.buffer, bytes.byteOffset, bytes.byteLength).toString('base64');
const bytesOf = (text) => new Uint8Array(Buffer.from(text, 'base64'));

function run(req) {
  if (req.op === 'decode') {
    const target = new Uint8Array(req.count * req.stride);
    MeshoptDecoder.decodeGltfBuffer(target, req.count, req.stride, bytesOf(req.source), req.mode, req.filter);
    return target;
  }
  if (req.op === 'encode') {
    return MeshoptEncoder.encodeGltfBuffer(bytesOf(req.data), req.count, req.stride, req.mode, req.version);
  }
  if (req.op === 'filter') {
    const values = new Float32Array(req.values);
    switch (req.filter) {
      case 'OCTAHEDRAL':
        return MeshoptEncoder.encodeFilterOct(values, req.count, req.stride, req.bits);
      case 'QUATERNION':
        return MeshoptEncoder.encodeFilterQuat(values, req.count, req.stride, req.bits);
      case 'EXPONENTIAL':
        return MeshoptEncoder.encodeFilterExp(values, req.count, req.stride, req.bits, req.expMode);
      case 'COLOR':
        return MeshoptEncoder.encodeFilterColor(values, req.count, req.stride, req.bits);
    }
  }
  throw new Error(`unknown request ${JSON.stringify(req.op)} / ${JSON.stringify(req.filter)}`);
}

async function main() {
  await MeshoptDecoder.ready;
  await MeshoptEncoder.ready;
  const requests = JSON.parse(fs.readFileSync(0, 'utf8'));
  const results = requests.map((req) => {
    try {
      return { ok: b64(run(req)) };
    } catch (err) {
      return { error: String(err && err.message ? err.message : err) };
    }
  });
  process.stdout.write(JSON.stringify(results) + '\n');
}

main().catch((err) => {
  console.error(String(err && err.stack ? err.stack : err));
  process.exit(1);
});
