#!/usr/bin/env bash
# Rebuild fleet/view/assets/three.min.js: the parts of three.js that the viewer uses, with
# OrbitControls, as one minified classic script that defines the global THREE. The versions
# are pinned here; the bundle is committed (package data), so neither a build nor a user needs
# npm. Needs Node.js and npm (the npm registry); writes nothing outside a temporary folder
# except the two files in fleet/view/assets/.
set -euo pipefail
THREE_VERSION=0.187.0
ESBUILD_VERSION=0.28.2
repo="$(cd "$(dirname "$0")/.." && pwd)"
assets="$repo/fleet/view/assets"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
cd "$tmp"
npm init -y >/dev/null
npm install --no-audit --no-fund --save-exact "three@$THREE_VERSION" "esbuild@$ESBUILD_VERSION" >/dev/null
cat >entry.js <<'JS'
export {
  ArrowHelper, BoxGeometry, BufferGeometry, CanvasTexture, CapsuleGeometry, Color,
  ConeGeometry, CylinderGeometry, DirectionalLight, DoubleSide, EdgesGeometry,
  Float32BufferAttribute, Group, HemisphereLight, Line, LineBasicMaterial, LineSegments, Mesh,
  MeshBasicMaterial, MeshStandardMaterial, OctahedronGeometry, PerspectiveCamera, PlaneGeometry, Raycaster,
  REVISION, Scene, SphereGeometry, Sprite, SpriteMaterial, TorusGeometry, Vector2, Vector3,
  WebGLRenderer,
} from "three";
export { OrbitControls } from "three/addons/controls/OrbitControls.js";
JS
npx esbuild entry.js --bundle --minify --format=iife --global-name=THREE \
    --legal-comments=none --target=es2020 --outfile=three.min.js
revision="${THREE_VERSION#0.}"
{
    echo "/* three.js r${revision%.*} (npm three@$THREE_VERSION) with OrbitControls, MIT License,"
    echo "   Copyright © three.js authors (see THREE_LICENSE). Bundled by"
    echo "   scripts/build_three_bundle.sh with esbuild $ESBUILD_VERSION: only the names the viewer uses. */"
    cat three.min.js
} >"$assets/three.min.js"
cp node_modules/three/LICENSE "$assets/THREE_LICENSE"
ls -l "$assets/three.min.js"
