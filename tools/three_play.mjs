#!/usr/bin/env node
// Load a glTF/GLB with three.js's GLTFLoader and MeshoptDecoder, as a web page would, and
// print its animations as three.js sees them, as one JSON document on stdout.
//
//   node tools/three_play.mjs FILE            the decoded tracks of every clip
//   node tools/three_play.mjs FILE --play -   ... and every clip played by an AnimationMixer
//                                             at the times read from stdin (a JSON array, s)
//
// Output: {"clips": [{"name", "duration", "tracks": [{"name", "node", "property",
// "interpolation", "times", "values", "valueSize"}], "play": [{"time", "nodes": [{"node",
// "property", "value"}]}]}]}. `node` is the glTF node index the track animates (the node
// whose mesh it is, for morph weights); values are the floats three.js holds (normalized
// integers already scaled). Textures are stubbed (no image decoding in node); nothing else is.
'use strict';
import fs from 'fs';
import path from 'path';
import url from 'url';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';

function readStdin() {
  return fs.readFileSync(0, 'utf8');
}

// FileLoader reports progress with the browser's ProgressEvent, which node lacks.
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) {
    super(type);
    Object.assign(this, init);
  }
};

class StubTextures {
  constructor() {
    this.name = 'quatanim_stub_textures';
  }
  loadTexture() {
    return Promise.resolve(new THREE.Texture());
  }
}

function load(file) {
  const data = fs.readFileSync(file);
  const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  const loader = new GLTFLoader();
  loader.setMeshoptDecoder(MeshoptDecoder);
  loader.register(() => new StubTextures());
  // External .bin files: three's FileLoader fetches them, and node's fetch reads no file:
  // URLs, so those are read here (only below the asset's own folder, as quatanim does).
  const dir = path.dirname(path.resolve(file));
  const base = url.pathToFileURL(dir + path.sep).href;
  const nodeFetch = globalThis.fetch;
  globalThis.fetch = async (input, init) => {
    const href = typeof input === 'string' ? input : input.url;
    if (!href.startsWith('file:')) return nodeFetch(input, init);
    const target = url.fileURLToPath(href);
    if (!target.startsWith(dir + path.sep)) throw new Error(`outside the asset's folder: ${href}`);
    return new Response(fs.readFileSync(target), { status: 200 });
  };
  return new Promise((resolve, reject) => loader.parse(buffer, base, resolve, reject));
}

/** glTF node index of an object (or of the nearest ancestor that is a glTF node). */
function nodeIndex(gltf, object) {
  for (let o = object; o; o = o.parent) {
    const assoc = gltf.parser.associations.get(o);
    if (assoc && assoc.nodes !== undefined) return assoc.nodes;
  }
  return null;
}

function trackInterpolation(track) {
  const mode = track.getInterpolation();
  if (mode === THREE.InterpolateDiscrete) return 'STEP';
  if (mode === THREE.InterpolateLinear) return 'LINEAR';
  return 'CUBICSPLINE'; // GLTFLoader's own cubic interpolants (InterpolateSmooth is not used)
}

function valueOf(object, property) {
  const v = object[property];
  if (property === 'morphTargetInfluences') return Array.from(v);
  return v.toArray();
}

async function main() {
  const args = process.argv.slice(2);
  const file = args[0];
  const play = args[1] === '--play';
  const times = play ? JSON.parse(readStdin()) : [];
  const gltf = await load(file);
  const root = gltf.scene || gltf.scenes[0];
  const clips = [];
  for (const clip of gltf.animations) {
    const tracks = [];
    const bound = [];
    for (const track of clip.tracks) {
      const parsed = THREE.PropertyBinding.parseTrackName(track.name);
      const object = THREE.PropertyBinding.findNode(root, parsed.nodeName);
      const node = object ? nodeIndex(gltf, object) : null;
      tracks.push({
        name: track.name,
        node,
        property: parsed.propertyName,
        interpolation: trackInterpolation(track),
        times: Array.from(track.times),
        values: Array.from(track.values),
        valueSize: track.getValueSize(),
      });
      if (object) bound.push({ object, node, property: parsed.propertyName });
    }
    const played = [];
    if (play) {
      const mixer = new THREE.AnimationMixer(root);
      const action = mixer.clipAction(clip);
      action.setLoop(THREE.LoopOnce, 1);
      action.clampWhenFinished = true;
      for (const t of times) {
        // Afresh for every time: a LoopOnce action that reached its end stays paused there.
        action.reset().play();
        mixer.setTime(Math.min(t, clip.duration));
        played.push({
          time: t,
          nodes: bound.map((b) => ({ node: b.node, property: b.property, value: valueOf(b.object, b.property) })),
        });
      }
      mixer.stopAllAction();
      mixer.uncacheRoot(root);
    }
    clips.push({ name: clip.name, duration: clip.duration, tracks, play: played });
  }
  process.stdout.write(JSON.stringify({ clips }) + '\n');
}

main().catch((err) => {
  console.error(String(err && err.stack ? err.stack : err));
  process.exit(1);
});
