// Loading glTF/GLB in node with three.js's GLTFLoader and MeshoptDecoder, as a web page
// would: shared by three_play.mjs, three_skin.mjs and three_tracks.mjs. Textures are stubbed
// (no image decoding in node); nothing else is.
import fs from 'fs';
import path from 'path';
import url from 'url';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';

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

const nodeFetch = globalThis.fetch;

/** The parsed glTF of `file` (GLTFLoader's result), once the meshopt decoder is ready. */
export async function load(file) {
  await MeshoptDecoder.ready;
  const data = fs.readFileSync(file);
  const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  const loader = new GLTFLoader();
  loader.setMeshoptDecoder(MeshoptDecoder);
  loader.register(() => new StubTextures());
  // External .bin files: three's FileLoader fetches them, and node's fetch reads no file:
  // URLs, so those are read here (only below the asset's own folder, as quatanim does).
  const dir = path.dirname(path.resolve(file));
  const base = url.pathToFileURL(dir + path.sep).href;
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
export function nodeIndex(gltf, object) {
  for (let o = object; o; o = o.parent) {
    const assoc = gltf.parser.associations.get(o);
    if (assoc && assoc.nodes !== undefined) return assoc.nodes;
  }
  return null;
}
