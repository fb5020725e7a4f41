// Shared helpers of the viscal pages: the token, JSON requests, units for display.
"use strict";
const viscal = (() => {
  const q = new URLSearchParams(location.search);
  if (q.get("token")) sessionStorage.setItem("viscal-token", q.get("token"));
  const token = () => sessionStorage.getItem("viscal-token") || "";
  async function api(method, url, body) {
    const opts = { method, headers: {} };
    if (method !== "GET") {
      opts.headers["Content-Type"] = "application/json";
      if (token()) opts.headers["X-Viscal-Token"] = token();
      opts.body = JSON.stringify(body || {});
    }
    const r = await fetch(url, opts);
    let data = null;
    try { data = await r.json(); } catch (e) { data = { error: r.statusText }; }
    if (!r.ok) throw new Error((data && data.error) || r.statusText);
    return data;
  }
  // displays only: the API is SI (m, rad)
  const cm = (m) => (m === null || m === undefined) ? "n/a" : (m * 100).toFixed(2);
  const deg = (r) => (r === null || r === undefined) ? "n/a" : (r * 180 / Math.PI).toFixed(2);
  function status(el, text, isError) {
    el.textContent = text; el.classList.toggle("error", !!isError);
  }
  function nav(here) {
    const links = [["live", "Live (GenVisCalData)"], ["summary", "Summary (SumVisCal)"], ["review", "Review (RoboVisCal)"], ["history", "History"]];
    const t = token() ? "?token=" + encodeURIComponent(token()) : "";
    document.getElementById("nav").innerHTML = links.map(([p, n]) =>
      `<a href="/${p}${t}" class="${p === here ? "here" : ""}" id="nav-${p}">${n}</a>`).join("");
  }
  return { api, cm, deg, status, nav, token };
})();
