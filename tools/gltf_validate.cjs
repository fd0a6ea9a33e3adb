#!/usr/bin/env node
// Khronos glTF-Validator driver for quatanim's tests.
//
//   node tools/gltf_validate.cjs FILE...      one JSON report summary per line, exit 1 on errors
//   node tools/gltf_validate.cjs --serve      read one path per stdin line, answer one JSON line
//
// External resources (.bin, images) are resolved next to the file, as a viewer would.
'use strict';
const fs = require('fs');
const path = require('path');
const readline = require('readline');
const validator = require('gltf-validator');

async function validate(file) {
  const data = new Uint8Array(fs.readFileSync(file));
  const dir = path.dirname(file);
  const report = await validator.validateBytes(data, {
    uri: path.basename(file),
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.join(dir, decodeURIComponent(uri)), (err, buf) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(buf)));
      }),
  });
  const issues = report.issues;
  return {
    file,
    numErrors: issues.numErrors,
    numWarnings: issues.numWarnings,
    numInfos: issues.numInfos,
    numHints: issues.numHints,
    messages: issues.messages.map((m) => ({
      code: m.code, severity: m.severity, pointer: m.pointer, offset: m.offset, message: m.message,
    })),
  };
}

async function main() {
  const args = process.argv.slice(2);
  if (args[0] === '--serve') {
    const rl = readline.createInterface({ input: process.stdin });
    for await (const line of rl) {
      const file = line.trim();
      if (!file) continue;
      let out;
      try {
        out = await validate(file);
      } catch (err) {
        out = { file, fatal: String(err) };
      }
      process.stdout.write(JSON.stringify(out) + '\n');
    }
    return;
  }
  let failed = false;
  for (const file of args) {
    const out = await validate(file);
    failed = failed || out.numErrors > 0;
    process.stdout.write(JSON.stringify(out) + '\n');
  }
  process.exit(failed ? 1 : 0);
}

main().catch((err) => { console.error(err); process.exit(2); });
