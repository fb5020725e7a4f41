// The board pages' shared parts: the TF block of a calibration, copy buttons, numbers.
"use strict";
const board = (() => {
  const mm = (m) => (m === null || m === undefined) ? "n/a" : (m * 1000).toFixed(2);
  const px = (p) => (p === null || p === undefined) ? "n/a" : p.toFixed(2);
  const deg3 = (r) => (r === null || r === undefined) ? "n/a" : (r * 180 / Math.PI).toFixed(3);
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  async function copy(id) {
    const el = document.getElementById(id);
    try { await navigator.clipboard.writeText(el.value); }
    catch (e) { el.select(); document.execCommand("copy"); }
    document.body.dataset.copied = id;
  }
  function tf(el, c) {
    if (!c) { el.innerHTML = "<p class='status'>no calibration from this page yet</p>"; return; }
    const t = c.tf, f = (v) => v.map((x) => x.toFixed(6)).join(" ");
    el.innerHTML = `
      <table id="tf-table">
        <tr><th>setup</th><td id="tf-setup">${esc(c.setup)}</td></tr>
        <tr><th>weighting</th><td id="tf-weighting">${esc(c.weighting)}</td></tr>
        <tr><th>freed</th><td>${esc(c.free.join(", "))} (${c.n_free} parameters, ${c.n_samples} samples)</td></tr>
        <tr><th>parent → child</th><td id="tf-frames">${esc(t.parent)} → ${esc(t.child)}</td></tr>
        <tr><th>xyz (m)</th><td id="tf-xyz">${f(t.xyz)}</td></tr>
        <tr><th>quaternion (x y z w)</th><td id="tf-quat">${f(t.quaternion)}</td></tr>
        <tr><th>σ translation / rotation</th><td id="tf-sigma">${mm(t.sigma_translation)} mm / ${deg3(t.sigma_rotation)}°</td></tr>
        <tr><th>change from previous</th><td>${t.change ? mm(t.change.translation) + " mm, " + viscal.deg(t.change.rotation) + "°" : "n/a"}</td></tr>
        <tr><th>history</th><td id="tf-history">calibration ${c.history.id} of ${esc(c.history.robot)}</td></tr>
      </table>
      <p class="status">${c.weighting_lines.map(esc).join("<br>")}</p>
      <h4>static_transform_publisher (ROS 2) <button onclick="board.copy('tf-ros2')" id="copy-ros2">copy</button></h4>
      <textarea id="tf-ros2" rows="3" cols="70" readonly>${esc(c.ros2)}</textarea>
      <h4>launch snippet (Python) <button onclick="board.copy('tf-launch')" id="copy-launch">copy</button></h4>
      <textarea id="tf-launch" rows="6" cols="70" readonly>${esc(c.launch_py)}</textarea>
      <h4>calibrated URDF <button onclick="board.copy('tf-urdf')" id="copy-urdf">copy</button></h4>
      <textarea id="tf-urdf" rows="4" cols="70" readonly>${esc(c.urdf_text)}</textarea>
      <p class="status" id="tf-files">written: ${Object.values(c.files).map(esc).join(", ")}</p>`;
  }
  return { mm, px, deg3, esc, copy, tf };
})();
