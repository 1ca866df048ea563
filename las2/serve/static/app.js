"use strict";
/* The las2 page: collects a pair (or a side-by-side image) and camera options, asks POST /api/disparity for a
 * json result, then shows its colour disparity, confidence, point cloud, timings and downloads. */
const $ = (id) => document.getElementById(id);
const files = { left: null, right: null, sbs: null };
const view = new PointCloudView($("cloud"));
let mode = "pair";

fetch("/api/health")
  .then((r) => r.json())
  .then((h) => {
    $("health").textContent = `model ${h.name} · ${h.device} · ${h.precision} · las2 ${h.version}`;
    $("health").title = `weights: ${h.weights}; uploads up to ${h.max_upload_mb} MB, ${h.max_megapixels} MP a view`;
  })
  .catch(() => ($("health").textContent = "server not reachable"));

function showError(message) {
  const box = $("error");
  box.textContent = message;
  box.hidden = !message;
}

function ready() {
  return mode === "sbs" ? files.sbs !== null : files.left !== null && files.right !== null;
}

function setFile(field, file) {
  files[field] = file || null;
  const zone = $(`drop-${field}`);
  zone.classList.toggle("filled", !!file);
  zone.querySelector(".name").textContent = file ? `${file.name} (${(file.size / 1e6).toFixed(2)} MB)` : "drop or click";
  const img = zone.querySelector("img");
  if (img.dataset.url) URL.revokeObjectURL(img.dataset.url);
  if (file) {
    img.dataset.url = URL.createObjectURL(file);
    img.onerror = () => (img.style.display = "none"); // TIFF, PPM: the browser cannot preview them
    img.style.display = "";
    img.src = img.dataset.url;
  }
  $("run").disabled = !ready();
}

for (const zone of document.querySelectorAll(".drop")) {
  const field = zone.dataset.field;
  const input = zone.querySelector("input[type=file]");
  input.addEventListener("change", () => setFile(field, input.files[0]));
  zone.addEventListener("dragover", (event) => {
    event.preventDefault();
    zone.classList.add("over");
  });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (event) => {
    event.preventDefault();
    zone.classList.remove("over");
    const dropped = [...event.dataTransfer.files];
    if (mode === "pair" && dropped.length >= 2) {
      dropped.sort((a, b) => a.name.localeCompare(b.name, undefined, { numeric: true }));
      setFile("left", dropped[0]);
      setFile("right", dropped[1]);
    } else if (dropped.length) {
      setFile(field, dropped[0]);
    }
  });
}

for (const radio of document.querySelectorAll("input[name=mode]")) {
  radio.addEventListener("change", () => {
    mode = radio.value;
    $("drop-left").hidden = $("drop-right").hidden = mode === "sbs";
    $("drop-sbs").hidden = mode !== "sbs";
    $("run").disabled = !ready();
  });
}

$("camera-kind").addEventListener("change", () => {
  for (const part of document.querySelectorAll(".camera-part")) part.hidden = part.dataset.kind !== $("camera-kind").value;
});

function request() {
  const form = new FormData();
  const query = new URLSearchParams({ format: "json" });
  if (mode === "sbs") form.append("sbs", files.sbs, files.sbs.name);
  else {
    form.append("left", files.left, files.left.name);
    form.append("right", files.right, files.right.name);
  }
  const kind = $("camera-kind").value;
  if (kind === "calib" && $("calib-file").files[0]) form.append("calib", $("calib-file").files[0]);
  if (kind === "rectify") {
    for (const file of $("rectify-file").files) form.append("rectify", file);
    query.set("calib_units", $("calib-units").value);
  }
  const numbers = kind === "numbers" ? ["fx", "fy", "cx", "cy", "baseline", "doffs"] : [];
  for (const name of numbers) if ($(name).value.trim() !== "") query.set(name, $(name).value.trim());
  if ($("max-disp").value.trim() !== "") query.set("max_disp", $("max-disp").value.trim());
  if ($("scale").value.trim() !== "") query.set("scale", $("scale").value.trim());
  return { form, query };
}

function loadImage(img, url) {
  return new Promise((resolve, reject) => {
    img.onload = resolve;
    img.onerror = () => reject(new Error(`cannot load ${url}`));
    img.src = url;
  });
}

function downloads(answer) {
  const list = $("downloads");
  list.replaceChildren();
  const items = [
    ["pfm", "PFM (float disparity, px)"],
    ["png16", "16-bit PNG (KITTI: disparity × 256)"],
    ["ply", "PLY (point cloud, metres)"],
    ["npy", "NPY (float32 disparity, px)"],
    ["color", "colour PNG"],
    ["conf", "confidence PNG"],
  ];
  for (const [kind, label] of items) {
    const item = document.createElement("li");
    if (answer.files[kind]) {
      const link = document.createElement("a");
      link.href = answer.files[kind];
      link.download = answer.names[kind];
      link.textContent = `${label}: ${answer.names[kind]}`;
      link.id = `download-${kind}`;
      item.append(link);
    } else {
      item.className = "off";
      item.textContent = `${label}: ${kind === "ply" ? answer.ply_message : "not available"}`;
    }
    list.append(item);
  }
}

async function run() {
  if (!ready()) return;
  showError("");
  $("run").disabled = true;
  $("busy").hidden = false;
  delete $("results").dataset.shown;
  const started = performance.now();
  try {
    const { form, query } = request();
    let response;
    try {
      response = await fetch(`/api/disparity?${query}`, { method: "POST", body: form });
    } catch (err) {
      throw new Error(`las2: error: cannot reach the server (${err.message})`);
    }
    const answer = await response.json().catch(() => ({ error: `las2: error: HTTP ${response.status}` }));
    if (!response.ok) throw new Error(answer.error || `las2: error: HTTP ${response.status}`);
    $("results").hidden = false;
    const cloud = fetch(answer.points)
      .then((r) => {
        if (!r.ok) throw new Error("las2: error: the point cloud is no longer stored; compute again");
        return r.arrayBuffer();
      })
      .then((buffer) => {
        const points = parsePoints(buffer);
        view.setPoints(points.xyz, points.rgb);
        view.render();
      });
    await Promise.all([
      loadImage($("disparity-img"), answer.files.color),
      answer.files.conf ? loadImage($("confidence-img"), answer.files.conf) : Promise.resolve(),
      cloud,
    ]);
    const [h, w] = answer.shape;
    const range = answer.range, colours = answer.color_range;
    $("range-lo").textContent = `${colours.min.toFixed(1)} px`;
    $("range-hi").textContent = `${colours.max.toFixed(1)} px`;
    $("range-text").textContent = `${w}×${h} px; disparity ${range.min.toFixed(2)} to ${range.max.toFixed(2)} px (blue = far, red = near)`;
    $("cloud-note").textContent = answer.intrinsics
      ? `(metres; baseline ${answer.intrinsics.baseline_m.toFixed(3)} m, fx ${answer.intrinsics.fx.toFixed(1)} px)`
      : "(no camera given: shape only, focal length taken as the image width)";
    const t = answer.timings;
    const shown = (performance.now() - started) / 1000;
    $("timing").textContent =
      `${shown.toFixed(2)} s for this pair, from sending to showing it ` +
      `(server: reading ${t.read_s.toFixed(2)} s, model ${t.model_s.toFixed(2)} s; ${answer.model.name} on ${answer.model.device})`;
    downloads(answer);
    $("results").dataset.shown = answer.id;
    $("results").dataset.seconds = shown.toFixed(3);
  } catch (err) {
    showError(err.message.startsWith("las2:") ? err.message : `las2: error: ${err.message}`);
  } finally {
    $("busy").hidden = true;
    $("run").disabled = !ready();
  }
}

$("run").addEventListener("click", run);
