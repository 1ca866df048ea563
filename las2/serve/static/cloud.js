"use strict";
/*
 * PointCloudView: draws a coloured point cloud on a 2-D canvas with a depth buffer, and lets the user orbit
 * (drag), zoom (wheel) and move (shift+drag or right-drag) around it; double-click resets the view.
 *
 * Points are in the left camera's frame: x right, y down, z forward (any unit). The first view looks from the
 * camera along +z, so the cloud starts out looking like the left image.
 */
class PointCloudView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.count = 0;
    this.xyz = new Float32Array(0);
    this.rgb = new Uint8Array(0);
    this.center = [0, 0, 0];
    this.radius = 1;
    this.pending = false;
    this.reset(false);
    this._bind();
  }

  /* xyz: Float32Array of 3N coordinates, rgb: Uint8Array of 3N colours. */
  setPoints(xyz, rgb) {
    this.xyz = xyz;
    this.rgb = rgb;
    this.count = Math.floor(xyz.length / 3);
    this.center = [0, 1, 2].map((axis) => this._median(axis));
    const distances = [];
    const stride = Math.max(1, Math.floor(this.count / 4000));
    for (let i = 0; i < this.count; i += stride) {
      const dx = xyz[3 * i] - this.center[0], dy = xyz[3 * i + 1] - this.center[1], dz = xyz[3 * i + 2] - this.center[2];
      distances.push(Math.sqrt(dx * dx + dy * dy + dz * dz));
    }
    distances.sort((a, b) => a - b);
    this.radius = distances.length ? Math.max(distances[Math.floor(distances.length * 0.9)], 1e-6) : 1;
    this.reset();
  }

  _median(axis) {
    const values = [];
    const stride = Math.max(1, Math.floor(this.count / 4000));
    for (let i = 0; i < this.count; i += stride) values.push(this.xyz[3 * i + axis]);
    values.sort((a, b) => a - b);
    return values.length ? values[Math.floor(values.length / 2)] : 0;
  }

  /* Back to the camera's own viewpoint. */
  reset(draw = true) {
    this.yaw = 0;
    this.pitch = 0;
    this.panX = 0;
    this.panY = 0;
    const c = this.center;
    const fromCamera = Math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    this.distance = Math.max(fromCamera, 1.5 * this.radius, 1e-6);
    this.homeDistance = this.distance;
    this.focal = this._fitFocal();
    this.spacing = this._spacing();
    if (draw) this.draw();
  }

  /* The median distance (canvas pixels, home view) between points next to each other in the map's row order:
   * how large a point must be drawn for the surface to look closed. */
  _spacing() {
    const gaps = [];
    const stride = Math.max(1, Math.floor(this.count / 4000));
    const project = (i) => {
      const z = this.xyz[3 * i + 2] - this.center[2] + this.distance;
      return [(this.focal * (this.xyz[3 * i] - this.center[0])) / z, (this.focal * (this.xyz[3 * i + 1] - this.center[1])) / z];
    };
    for (let i = 0; i + 1 < this.count; i += stride) {
      const [u0, v0] = project(i), [u1, v1] = project(i + 1);
      gaps.push(Math.hypot(u1 - u0, v1 - v0));
    }
    gaps.sort((a, b) => a - b);
    return gaps.length ? gaps[Math.floor(gaps.length / 2)] : 1;
  }

  /* The focal length (canvas pixels) at which 96 % of the points fall inside the canvas from the home view. */
  _fitFocal() {
    const width = this.canvas.width, height = this.canvas.height;
    const across = [], down = [];
    const stride = Math.max(1, Math.floor(this.count / 4000));
    for (let i = 0; i < this.count; i += stride) {
      const z = this.xyz[3 * i + 2] - this.center[2] + this.distance;
      if (z <= 0) continue;
      across.push(Math.abs(this.xyz[3 * i] - this.center[0]) / z);
      down.push(Math.abs(this.xyz[3 * i + 1] - this.center[1]) / z);
    }
    if (!across.length) return 0.5 * width / Math.tan(Math.PI / 6);
    across.sort((a, b) => a - b);
    down.sort((a, b) => a - b);
    const q = Math.floor(across.length * 0.98);
    const fit = Math.min((0.48 * width) / Math.max(across[q], 1e-6), (0.48 * height) / Math.max(down[q], 1e-6));
    return Math.max(1, Math.min(fit, 50 * width));
  }

  /* Redraw on the next animation frame (several changes in one frame draw once). */
  draw() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.render();
    });
  }

  render() {
    const width = this.canvas.width, height = this.canvas.height;
    if (!this.image || this.image.width !== width || this.image.height !== height) {
      this.image = this.ctx.createImageData(width, height);
      this.pixels = new Uint32Array(this.image.data.buffer);
      this.depth = new Float32Array(width * height);
    }
    const pixels = this.pixels, depth = this.depth;
    pixels.fill(0xff1a1310); // opaque #10131a (the canvas memory is little-endian RGBA)
    depth.fill(Infinity);
    const focal = this.focal;
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw), cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const [c0, c1, c2] = this.center;
    const near = 1e-3 * this.radius;
    const zoom = this.homeDistance / this.distance;
    const splat = Math.max(1, Math.min(12, Math.ceil(1.15 * this.spacing * zoom)));
    const xyz = this.xyz, rgb = this.rgb, halfW = width / 2, halfH = height / 2;
    let drawn = 0;
    for (let i = 0; i < this.count; i++) {
      const x = xyz[3 * i] - c0, y = xyz[3 * i + 1] - c1, z = xyz[3 * i + 2] - c2;
      const x1 = cy * x - sy * z, z1 = sy * x + cy * z; // yaw about the vertical axis
      const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1 + this.distance; // pitch, then step back
      if (z2 <= near) continue;
      const u = Math.floor(halfW + focal * (x1 + this.panX) / z2);
      const v = Math.floor(halfH + focal * (y2 + this.panY) / z2);
      if (u < 0 || v < 0 || u >= width || v >= height) continue;
      const colour = 0xff000000 | (rgb[3 * i + 2] << 16) | (rgb[3 * i + 1] << 8) | rgb[3 * i];
      for (let dv = 0; dv < splat && v + dv < height; dv++) {
        let k = (v + dv) * width + u;
        for (let du = 0; du < splat && u + du < width; du++, k++) {
          if (z2 < depth[k]) {
            depth[k] = z2;
            pixels[k] = colour;
          }
        }
      }
      drawn++;
    }
    this.ctx.putImageData(this.image, 0, 0);
    this.canvas.dataset.points = String(this.count);
    this.canvas.dataset.drawn = String(drawn);
  }

  _bind() {
    const canvas = this.canvas;
    let last = null, moving = false;
    canvas.addEventListener("pointerdown", (event) => {
      canvas.setPointerCapture(event.pointerId);
      last = [event.clientX, event.clientY];
      moving = event.shiftKey || event.button === 2;
      canvas.style.cursor = "grabbing";
    });
    canvas.addEventListener("pointermove", (event) => {
      if (last === null) return;
      const dx = event.clientX - last[0], dy = event.clientY - last[1];
      last = [event.clientX, event.clientY];
      if (moving) {
        const perPixel = (this.distance / this.focal) * (canvas.width / Math.max(1, canvas.clientWidth));
        this.panX += dx * perPixel;
        this.panY += dy * perPixel;
      } else {
        this.yaw += dx * 0.008;
        this.pitch = Math.max(-1.55, Math.min(1.55, this.pitch - dy * 0.008));
      }
      this.draw();
    });
    const release = () => {
      last = null;
      canvas.style.cursor = "";
    };
    canvas.addEventListener("pointerup", release);
    canvas.addEventListener("pointercancel", release);
    canvas.addEventListener("contextmenu", (event) => event.preventDefault());
    canvas.addEventListener(
      "wheel",
      (event) => {
        event.preventDefault();
        const factor = Math.exp(Math.max(-1, Math.min(1, event.deltaY * 0.0015)));
        this.distance = Math.max(1e-3 * this.radius, Math.min(50 * this.homeDistance, this.distance * factor));
        this.draw();
      },
      { passive: false },
    );
    canvas.addEventListener("dblclick", () => this.reset());
  }
}

/* Parse the server's point format: "L2PC", uint32 N, N*3 float32 xyz, N*3 uint8 rgb (little-endian). */
function parsePoints(buffer) {
  const head = new Uint8Array(buffer, 0, 4);
  if (String.fromCharCode(...head) !== "L2PC") throw new Error("not a point cloud");
  const count = new DataView(buffer).getUint32(4, true);
  return { xyz: new Float32Array(buffer, 8, 3 * count), rgb: new Uint8Array(buffer, 8 + 12 * count, 3 * count) };
}
