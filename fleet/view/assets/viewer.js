/* fleet view: an interactive 3D replay of exported flights, drawn with three.js (the global
 * THREE, inlined before this script). The data is the JSON of <script id="fleet-data">, written
 * by fleet.view (see docs/guide/viewer.md). World coordinates are cells, z up. */
(function () {
  "use strict";

  const DATA = JSON.parse(document.getElementById("fleet-data").textContent);
  const UAV_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
    "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"];
  const KIND_COLORS = {
    building: "#9aa5b1", tower: "#b5835a", chimney: "#8d8d8d", line: "#f2c14e",
    cooling_tower: "#cfc6b4", structure: "#a3b18a", sphere: "#7fb7be", tank: "#84a59d",
  };
  const SPARE_KIND_COLORS = ["#a98467", "#b56576", "#6d597a", "#e9c46a", "#6c8ead", "#c08497"];
  const POINT_COLOR = "#f1f1f1";
  const BACKGROUND = "#1d2633";
  const OUTCOME_LOOK = {  // how the end of a flight is marked (any other outcome: a ring)
    reached: {color: "#3ddc84", label: "reached: ring"},
    crashed: {color: "#ff3b30", label: "crashed: cross + kind"},
    battery: {color: "#ff9f0a", label: "battery empty: cube"},
    landed: {color: "#64d2ff", label: "landed: down-triangle"},
    timeout: {color: "#b0b0b0", label: "timeout: grey ring"},
  };

  const el = (id) => document.getElementById(id);
  // a table's own entry for a key read from the export (never Object.prototype's, "__proto__")
  const own = (table, key) =>
    (Object.prototype.hasOwnProperty.call(table, key) ? table[key] : undefined);
  const state = {episode: 0, step: 0, picked: 0, playing: false, timer: null};
  const errors = [];
  window.addEventListener("error", (e) => errors.push(String(e.message)));

  // ------------------------------------------------------------------ three.js basics
  const canvas = el("view");
  const renderer = new THREE.WebGLRenderer({canvas, antialias: true});
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(BACKGROUND);
  const camera = new THREE.PerspectiveCamera(35, 1, 0.1, 5000);
  camera.up.set(0, 0, 1);
  const controls = new THREE.OrbitControls(camera, canvas);
  controls.enableDamping = false;
  controls.addEventListener("change", render);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x445566, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(-0.4, -0.7, 1.0);
  scene.add(sun);
  let world = null;  // the THREE.Group of the episode shown
  let drawn = null;  // what setStep moves: markers, trails, lines, points, outcomes

  let pending = false;
  function render() {  // at the next frame, once however many changes come before it
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      renderer.render(scene, camera);
    });
  }

  function resize() {
    const w = canvas.clientWidth || window.innerWidth;
    const h = canvas.clientHeight || window.innerHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
    render();
  }
  window.addEventListener("resize", resize);

  // ------------------------------------------------------------------ helpers
  function kindColor(kind) {
    if (own(KIND_COLORS, kind)) return own(KIND_COLORS, kind);
    let h = 0;
    for (const c of String(kind)) h = (h * 31 + c.charCodeAt(0)) >>> 0;
    return SPARE_KIND_COLORS[h % SPARE_KIND_COLORS.length];
  }
  const uavColor = (i) => UAV_COLORS[i % UAV_COLORS.length];
  const ep = () => DATA.episodes[state.episode];
  const sceneOf = (e) => DATA.scenes[e.scene];
  const nPos = (u) => u.positions.length / 3;
  const posIndex = (u, t) => Math.min(t, nPos(u) - 1);
  const posAt = (u, t) => {
    const k = 3 * posIndex(u, t);
    return [u.positions[k], u.positions[k + 1], u.positions[k + 2]];
  };
  const v3 = (p) => new THREE.Vector3(p[0], p[1], p[2]);
  const fmt = (x, d) => Number(x).toFixed(d);

  function solid(color, opts) {
    return new THREE.MeshStandardMaterial(Object.assign(
      {color, roughness: 0.75, metalness: 0.05}, opts || {}));
  }

  function textSprite(text, color, height) {
    const c = document.createElement("canvas");
    const ctx = c.getContext("2d");
    ctx.font = "bold 44px sans-serif";
    c.width = Math.ceil(ctx.measureText(text).width) + 16;
    c.height = 60;
    ctx.font = "bold 44px sans-serif";
    ctx.fillStyle = "rgba(0,0,0,0.55)";
    ctx.fillRect(0, 0, c.width, c.height);
    ctx.fillStyle = color;
    ctx.fillText(text, 8, 46);
    const tex = new THREE.CanvasTexture(c);
    const sprite = new THREE.Sprite(new THREE.SpriteMaterial({map: tex, depthTest: false}));
    sprite.scale.set(height * c.width / c.height, height, 1);
    sprite.renderOrder = 10;
    return sprite;
  }

  function line(points, color, opacity) {
    const g = new THREE.BufferGeometry().setFromPoints(points.map(v3));
    const m = new THREE.LineBasicMaterial({color, transparent: opacity < 1, opacity});
    return new THREE.Line(g, m);
  }

  // ------------------------------------------------------------------ the plant
  function obstacleObject(o) {
    const mat = solid(kindColor(o.kind), {side: THREE.DoubleSide});
    const c = v3(o.center);
    let obj;
    if (o.shape === "box") {
      obj = new THREE.Mesh(new THREE.BoxGeometry(o.sizes[0], o.sizes[1], o.sizes[2]), mat);
      obj.position.copy(c);
      obj.rotation.z = (o.yaw || 0) * Math.PI / 180;
    } else if (o.shape === "cylinder") {
      const [r, h] = o.sizes;
      obj = new THREE.Mesh(new THREE.CylinderGeometry(r, r, h, 32), mat);
      obj.rotation.x = Math.PI / 2;  // three's cylinders stand on y; the world's on z
      obj.position.copy(c);
    } else if (o.shape === "capsule") {
      const [r, len] = o.sizes;
      const axis = v3(o.axis || [0, 0, 1]).normalize();
      obj = new THREE.Group();
      // a power line is thinner than a pixel from afar: its axis is also drawn as a line
      const body = new THREE.Mesh(new THREE.CapsuleGeometry(Math.max(r, 0.05), len, 4, 12), mat);
      body.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), axis);
      obj.add(body);
      const half = axis.clone().multiplyScalar(len / 2);
      obj.add(line([half.clone().negate().toArray(), half.toArray()], kindColor(o.kind), 1));
      obj.position.copy(c);
    } else if (o.shape === "sphere") {
      obj = new THREE.Mesh(new THREE.SphereGeometry(o.sizes[0], 32, 16), mat);
      obj.position.copy(c);
    } else if (o.shape === "mesh" && o.vertices && o.faces) {
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.Float32BufferAttribute(o.vertices, 3));
      g.setIndex(o.faces);
      g.computeVertexNormals();
      obj = new THREE.Mesh(g, mat);
    } else {  // a mesh without its triangles, or a shape this viewer does not know: its box
      const g = new THREE.BoxGeometry(o.sizes[0] || 1, o.sizes[1] || 1, o.sizes[2] || 1);
      obj = new THREE.LineSegments(new THREE.EdgesGeometry(g),
        new THREE.LineBasicMaterial({color: kindColor(o.kind)}));
      obj.position.copy(c);
    }
    obj.userData = {kind: o.kind, shape: o.shape};
    return obj;
  }

  function groundAndBounds(b) {
    const g = new THREE.Group();
    const ground = new THREE.Mesh(new THREE.PlaneGeometry(b[0], b[1]),
      solid("#2f3b2f", {roughness: 1}));
    ground.position.set(b[0] / 2, b[1] / 2, -0.01);
    g.add(ground);
    const step = b[0] > 60 ? 10 : 5;
    const pts = [];
    for (let x = 0; x <= b[0] + 1e-9; x += step) pts.push(x, 0, 0, x, b[1], 0);
    for (let y = 0; y <= b[1] + 1e-9; y += step) pts.push(0, y, 0, b[0], y, 0);
    const grid = new THREE.BufferGeometry();
    grid.setAttribute("position", new THREE.Float32BufferAttribute(pts, 3));
    g.add(new THREE.LineSegments(grid,
      new THREE.LineBasicMaterial({color: "#55705a", transparent: true, opacity: 0.8})));
    const box = new THREE.LineSegments(
      new THREE.EdgesGeometry(new THREE.BoxGeometry(b[0], b[1], b[2])),
      new THREE.LineBasicMaterial({color: "#8fa3bf", transparent: true, opacity: 0.6}));
    box.position.set(b[0] / 2, b[1] / 2, b[2] / 2);
    g.add(box);
    return g;
  }

  function windArrow(e, b) {
    const w = e.wind || [0, 0, 0];
    const speed = Math.hypot(w[0], w[1], w[2]);
    el("wind").textContent = speed > 0
      ? `wind ${fmt(speed, 1)} km/h toward ${fmt((Math.atan2(w[1], w[0]) * 180 / Math.PI + 360) % 360, 0)}°`
      : "no wind";
    if (speed === 0) return null;
    const dir = v3(w).normalize();
    const len = Math.max(b[0], b[1]) * (0.06 + 0.1 * Math.min(speed / 40, 1));
    const origin = new THREE.Vector3(b[0] * 0.08, b[1] * 0.92, b[2] * 1.05);
    const arrow = new THREE.ArrowHelper(dir, origin, len, 0x9ad0ff, len * 0.3, len * 0.18);
    const label = textSprite(`wind ${fmt(speed, 0)} km/h`, "#9ad0ff", len * 0.22);
    const g = new THREE.Group();
    g.add(arrow);
    label.position.copy(origin).add(new THREE.Vector3(0, 0, len * 0.3));
    g.add(label);
    return g;
  }

  // ------------------------------------------------------------------ outcome markers
  function outcomeMarker(u, i, size) {
    const look = own(OUTCOME_LOOK, u.outcome) || {color: "#ffffff"};
    const g = new THREE.Group();
    const mat = new THREE.MeshBasicMaterial({color: look.color});
    if (u.outcome === "crashed") {
      for (const a of [Math.PI / 4, -Math.PI / 4]) {  // an X seen from above and from aside
        const flat = new THREE.Mesh(new THREE.BoxGeometry(size * 2.6, size * 0.35, size * 0.35), mat);
        flat.rotation.z = a;
        const upright = flat.clone();
        upright.rotation.set(0, a, 0);
        g.add(flat, upright);
      }
      const label = textSprite(u.crash || "crash", look.color, size * 1.4);
      label.position.set(0, 0, size * 2.2);
      g.add(label);
    } else if (u.outcome === "battery") {
      g.add(new THREE.Mesh(new THREE.BoxGeometry(size * 1.6, size * 1.6, size * 1.6), mat));
    } else if (u.outcome === "landed") {
      const cone = new THREE.Mesh(new THREE.ConeGeometry(size * 1.2, size * 1.8, 3), mat);
      cone.rotation.x = -Math.PI / 2;  // apex down (three's cones point along +y)
      cone.position.z = size * 1.6;
      g.add(cone);
    } else {  // reached, timeout, anything else: a ring around the last position
      const ring = new THREE.Mesh(new THREE.TorusGeometry(size * 1.5, size * 0.22, 8, 32), mat);
      g.add(ring);
    }
    g.position.copy(v3(posAt(u, nPos(u) - 1)));
    g.userData = {uav: i, outcome: u.outcome};
    return g;
  }

  // ------------------------------------------------------------------ one episode
  function dispose(group) {  // free the GPU memory of an episode no longer shown
    group.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      for (const m of [].concat(o.material || [])) {
        if (m.map) m.map.dispose();
        m.dispose();
      }
    });
  }

  function buildEpisode() {
    if (world) {
      scene.remove(world);
      dispose(world);
    }
    world = new THREE.Group();
    const e = ep();
    const sc = sceneOf(e);
    const b = sc.bounds;
    world.add(groundAndBounds(b));
    const plant = new THREE.Group();
    sc.obstacles.forEach((o) => plant.add(obstacleObject(o)));
    world.add(plant);
    const arrow = windArrow(e, b);
    if (arrow) world.add(arrow);
    const size = Math.max(e.uav_radius || 0.4, 0.02 * Math.max(b[0], b[1]) / 2);
    const pointGeo = new THREE.SphereGeometry(Math.max(size * 0.9, 0.3), 16, 10);
    const points = e.targets.map((p) => {
      const m = new THREE.Mesh(pointGeo, new THREE.MeshBasicMaterial({color: POINT_COLOR}));
      m.position.copy(v3(p));
      world.add(m);
      const halo = new THREE.Mesh(new THREE.SphereGeometry(e.target_radius, 20, 12),
        new THREE.MeshBasicMaterial({color: POINT_COLOR, transparent: true, opacity: 0.12,
          depthWrite: false}));
      m.add(halo);
      return m;
    });
    const markerGeo = new THREE.OctahedronGeometry(size * 1.5);
    const uavs = e.uavs.map((u, i) => {
      const col = uavColor(i);
      const all = [];
      for (let k = 0; k < nPos(u); k++) all.push(posAt(u, k));
      const ghost = line(all, col, 0.25);
      const flown = line(all, col, 1.0);
      const marker = new THREE.Mesh(markerGeo, solid(col, {emissive: col, emissiveIntensity: 0.35}));
      const toPoint = line([all[0], all[0]], col, 0.7);
      const drop = line([[0, 0, 0], [0, 0, -1]], col, 0.45);  // down to the ground: height
      const outcome = u.outcome ? outcomeMarker(u, i, size) : null;
      marker.userData = {uav: i};
      marker.add(drop);
      world.add(ghost, flown, marker, toPoint);
      if (outcome) world.add(outcome);
      return {ghost, flown, marker, toPoint, drop, outcome};
    });
    drawn = {points, uavs, plant};
    scene.add(world);
    el("step").max = String(e.steps);
    fillUavPicker();
    legend();
    if (!state.framed) frame(b);
  }

  function frame(b) {
    const span = Math.max(b[0], b[1], b[2]);
    controls.target.set(b[0] / 2, b[1] / 2, b[2] * 0.2);
    camera.position.set(b[0] * 0.5 - span * 0.75, b[1] * 0.5 - span * 1.45, span * 1.05);
    camera.near = span / 500;
    camera.far = span * 20;
    camera.updateProjectionMatrix();
    controls.update();
    state.framed = true;
  }

  // ------------------------------------------------------------------ the clock
  function inspectedBy(e, k, t) {
    if (e.inspected_at) {
      const at = e.inspected_at[k];
      return at && at[0] <= t ? at[1] : -1;
    }
    // an export without replay: only the end state is known
    return e.targets_inspected_end && e.targets_inspected_end[k] && t >= e.steps ? -2 : -1;
  }

  function setStep(t) {
    const e = ep();
    t = Math.max(0, Math.min(e.steps, Math.round(Number(t) || 0)));
    state.step = t;
    el("step").value = String(t);
    el("step-label").textContent = `step ${t} / ${e.steps}`;
    e.uavs.forEach((u, i) => {
      const d = drawn.uavs[i];
      const p = posAt(u, t);
      d.marker.position.set(p[0], p[1], p[2]);
      d.drop.scale.set(1, 1, p[2] / d.marker.scale.z);
      d.flown.geometry.setDrawRange(0, posIndex(u, t) + 1);
      const g = u.assigned && u.assigned.length ? u.assigned[posIndex(u, t)] : -1;
      const flying = t < nPos(u) - 1 || !u.outcome;
      d.toPoint.visible = g >= 0 && g < e.targets.length && flying;
      if (d.toPoint.visible) {
        const attr = d.toPoint.geometry.attributes.position;
        attr.setXYZ(0, p[0], p[1], p[2]);
        attr.setXYZ(1, e.targets[g][0], e.targets[g][1], e.targets[g][2]);
        attr.needsUpdate = true;
        d.toPoint.geometry.computeBoundingSphere();
      }
      if (d.outcome) d.outcome.visible = t >= nPos(u) - 1;
    });
    drawn.points.forEach((m, k) => {
      const who = inspectedBy(e, k, t);
      const col = who >= 0 ? uavColor(who) : who === -2 ? "#ffd60a" : POINT_COLOR;
      m.material.color.set(col);
      m.children[0].material.color.set(col);
      m.userData.inspectedBy = who;
    });
    showPicked();
    render();
  }

  function setEpisode(k) {
    k = Math.max(0, Math.min(DATA.episodes.length - 1, Math.round(Number(k) || 0)));
    state.episode = k;
    el("episode").value = String(k);
    state.picked = Math.min(state.picked, ep().uavs.length - 1);
    buildEpisode();
    setStep(0);
    pick(state.picked);  // the new episode's trails, highlighted as picked
  }

  function pick(i) {
    const e = ep();
    state.picked = Math.max(0, Math.min(e.uavs.length - 1, Math.round(Number(i) || 0)));
    el("uav").value = String(state.picked);
    drawn.uavs.forEach((d, j) => {
      const on = j === state.picked;
      d.flown.material.opacity = on ? 1.0 : 0.55;
      d.flown.material.transparent = !on;
      d.ghost.material.opacity = on ? 0.45 : 0.18;
      d.marker.scale.setScalar(on ? 1.5 : 1.0);
      d.drop.scale.set(1, 1, d.marker.position.z / d.marker.scale.z);
    });
    showPicked();
    render();
  }

  function actionText(a) {
    if (a === null || a === undefined) return "none yet";
    const off = DATA.action_offsets && DATA.action_offsets[a];
    if (!off) return `#${a}`;
    const axis = (v, n) => (v > 0 ? `+${n}` : v < 0 ? `−${n}` : "");
    const words = [axis(off[0], "x"), axis(off[1], "y"), axis(off[2], "z")].filter(Boolean);
    return `#${a} (${words.length ? words.join(" ") : "hover"})`;
  }

  function pickedInfo() {
    const e = ep();
    const i = state.picked;
    const u = e.uavs[i];
    const t = state.step;
    const k = posIndex(u, t);
    const g = u.assigned && u.assigned.length ? u.assigned[k] : null;
    return {
      uav: i,
      agent: u.agent,
      step: k,
      position: posAt(u, t),
      battery: u.battery ? u.battery[k] : null,
      point: g,
      action: k > 0 && u.actions.length >= k ? u.actions[k - 1] : null,
      outcome: k >= nPos(u) - 1 ? u.outcome : null,
      crash: k >= nPos(u) - 1 ? u.crash : null,
    };
  }

  function showPicked() {
    const info = pickedInfo();
    const e = ep();
    el("uav-name").textContent = info.agent;
    el("uav-name").style.color = uavColor(info.uav);
    el("uav-step").textContent = String(info.step);
    el("uav-position").textContent = info.position.map((x) => fmt(x, 2)).join(", ");
    const bat = el("uav-battery");
    bat.dataset.value = info.battery === null ? "" : String(info.battery);
    bat.textContent = info.battery === null ? "n/a" : `${fmt(100 * info.battery, 1)} %`;
    el("battery-bar").style.width = info.battery === null ? "0" : `${100 * info.battery}%`;
    el("battery-bar").style.background = info.battery !== null && info.battery < 0.2
      ? "#ff453a" : "#30d158";
    const g = info.point;
    el("uav-point").textContent = g === null || g === undefined ? "n/a"
      : g < 0 ? "none (holds)" : `#${g} at ${e.targets[g].map((x) => fmt(x, 1)).join(", ")}`;
    el("uav-action").textContent = actionText(info.action);
    el("uav-outcome").textContent = info.outcome
      ? info.outcome + (info.crash ? ` (${info.crash})` : "") : "flying";
  }

  // ------------------------------------------------------------------ controls and legend
  function fillUavPicker() {
    const sel = el("uav");
    sel.replaceChildren();
    ep().uavs.forEach((u, i) => {
      const o = document.createElement("option");
      o.value = String(i);
      o.textContent = `${u.agent} — ${u.outcome || "flying"}`;
      sel.appendChild(o);
    });
    sel.value = String(state.picked);
  }

  // every string of the export reaches the page as text (textContent), never as markup
  function node(tag, text, cls) {
    const n = document.createElement(tag);
    if (text !== undefined) n.textContent = String(text);
    if (cls) n.className = cls;
    return n;
  }

  function legendRow(color, text, round) {
    const row = node("div");
    const sw = node("span", undefined, round ? "sw round" : "sw");
    sw.style.background = color;  // CSSOM, not markup: a colour this script chose
    row.append(sw, document.createTextNode(String(text)));
    return row;
  }

  function legend() {
    const e = ep();
    const kinds = [...new Set(sceneOf(e).obstacles.map((o) => o.kind || o.shape))];
    const parts = [node("b", "plant"), ...kinds.map((k) => legendRow(kindColor(k), k))];
    // a big fleet's UAVs in three columns, so the legend fits without scrolling
    const uavs = node("div", undefined, e.uavs.length > 8 ? "uavs grid" : "uavs");
    uavs.append(...e.uavs.map((u, i) => legendRow(uavColor(i), u.agent, true)));
    parts.push(node("b", "UAVs"), uavs,
      legendRow("#8fa3bf", "◆ now · trail flown / ahead · line to its point"),
      node("b", "points"), legendRow(POINT_COLOR, "not yet inspected", true),
      legendRow("linear-gradient(90deg,#1f77b4,#ff7f0e,#2ca02c)", "inspected (by UAV colour)",
        true));
    if (!e.inspected_at) {
      parts.push(legendRow("#ffd60a", "inspected by the end (export without steps)", true));
    }
    const outs = [...new Set(e.uavs.map((u) => u.outcome).filter(Boolean))];
    parts.push(node("b", "flight ends"), ...outs.map((o) => {
      const look = own(OUTCOME_LOOK, o);
      return legendRow(look ? look.color : "#fff", look ? look.label : o);
    }));
    el("legend").replaceChildren(...parts);
  }

  function play(on) {
    state.playing = on;
    el("play").textContent = on ? "❚❚ pause" : "▶ play";
    clearInterval(state.timer);
    if (!on) return;
    if (state.step >= ep().steps) setStep(0);
    state.timer = setInterval(() => {
      if (state.step >= ep().steps) return play(false);
      setStep(state.step + 1);
    }, 1000 / Number(el("speed").value));
  }

  function setupControls() {
    const sel = el("episode");
    DATA.episodes.forEach((e, k) => {
      const o = document.createElement("option");
      o.value = String(k);
      const done = e.targets_inspected !== undefined ? ` · ${e.targets_inspected}/${e.targets.length} points` : "";
      o.textContent = `episode ${e.episode} · seed ${e.seed}${done}`;
      sel.appendChild(o);
    });
    sel.addEventListener("change", () => { play(false); setEpisode(sel.value); });
    el("uav").addEventListener("change", () => pick(el("uav").value));
    el("step").addEventListener("input", () => setStep(el("step").value));
    el("play").addEventListener("click", () => play(!state.playing));
    el("speed").addEventListener("change", () => { if (state.playing) play(true); });
    const ray = new THREE.Raycaster();
    canvas.addEventListener("click", (ev) => {  // click a UAV's marker to pick it
      const r = canvas.getBoundingClientRect();
      const ndc = new THREE.Vector2(((ev.clientX - r.left) / r.width) * 2 - 1,
        -((ev.clientY - r.top) / r.height) * 2 + 1);
      ray.setFromCamera(ndc, camera);
      const hit = ray.intersectObjects(drawn.uavs.map((d) => d.marker))[0];
      if (hit) pick(hit.object.userData.uav);
    });
    window.addEventListener("keydown", (ev) => {
      if (ev.key === " ") { play(!state.playing); ev.preventDefault(); }
      if (ev.key === "ArrowRight") setStep(state.step + 1);
      if (ev.key === "ArrowLeft") setStep(state.step - 1);
    });
  }

  // ------------------------------------------------------------------ start, and the test API
  const meta = DATA.meta || {};
  el("title").textContent = meta.title || "fleet view";
  el("subtitle").textContent = [meta.scenario, meta.learner && `${meta.learner} policy`,
    meta.policy, `${DATA.episodes.length} episode${DATA.episodes.length === 1 ? "" : "s"}`]
    .filter(Boolean).join(" · ");
  setupControls();
  resize();
  setEpisode(0);

  window.fleetView = {
    /** The episode shown: how many obstacles, points and UAVs it draws, its steps. */
    summary() {
      const e = ep();
      return {
        episodes: DATA.episodes.length,
        episode: state.episode,
        seed: e.seed,
        steps: e.steps,
        step: state.step,
        picked: state.picked,
        obstacles: drawn.plant.children.length,
        points: drawn.points.length,
        uavs: drawn.uavs.length,
        kinds: drawn.plant.children.map((o) => o.userData.kind),
        shapes: drawn.plant.children.map((o) => o.userData.shape),
        triangles: drawn.plant.children.map((o) =>
          (o.userData.shape === "mesh" && o.geometry && o.geometry.index
            ? o.geometry.index.count / 3 : 0)),
      };
    },
    setEpisode, setStep, pick, pickedInfo,
    play: () => play(true),
    pause: () => play(false),
    /** Where each UAV's marker is drawn now (world cells). */
    markers: () => drawn.uavs.map((d) => d.marker.position.toArray()),
    /** Indices of the points drawn as inspected now. */
    inspected: () => drawn.points.map((m, k) => (m.userData.inspectedBy !== -1 ? k : -1))
      .filter((k) => k >= 0),
    /** The outcome markers shown now: [{uav, outcome}]. */
    outcomes: () => drawn.uavs.filter((d) => d.outcome && d.outcome.visible)
      .map((d) => Object.assign({}, d.outcome.userData)),
    /** CSS pixel of a world point [x, y, z] on the canvas. */
    screenOf(p) {
      const v = v3(p).project(camera);
      const r = canvas.getBoundingClientRect();
      return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
    },
    errors,
    three: THREE.REVISION,
  };
  document.body.dataset.ready = "1";
})();
