// The map page: the anomalies and the roughness of the area in view, loaded as the map moves.
"use strict";

(function () {
  const config = JSON.parse(document.body.dataset.config);
  // Most features of one layer loaded for one view (pages of PAGE_SIZE): beyond it the count
  // says that not all are shown.
  const PAGE_SIZE = 500;
  const MAX_FEATURES = 5000;
  // IRI classes (m/km), smooth to rough: [upper bound, colour, label] (app/plotting.py)
  const IRI_CLASSES = config.iriClasses.map(([upper, c, label]) => [upper ?? Infinity, c, label]);
  const COLOURS = { speed_bump: "#d62728", pothole: "#1f77b4" };
  const NAMES = { speed_bump: "speed bump", pothole: "pothole" };

  // the view is kept in the address (#zoom/lat/lon), so that a link shows the same place
  const view = location.hash.slice(1).split("/").map(Number);
  const linked = view.length === 3 && view.every(Number.isFinite);
  const map = L.map("map", linked ? { center: [view[1], view[2]], zoom: view[0] }
    : { center: config.center, zoom: config.zoom });
  map.on("moveend", () => {
    const c = map.getCenter();
    history.replaceState(null, "", `#${map.getZoom()}/${c.lat.toFixed(5)}/${c.lng.toFixed(5)}`);
  });
  if (config.tileUrl) {
    // a tile that cannot be fetched stays hidden: the plain background shows through
    L.tileLayer(config.tileUrl, { attribution: config.tileAttribution, maxZoom: 19 })
      .addTo(map);
  }
  L.control.scale({ imperial: false }).addTo(map);
  const roughness = L.layerGroup().addTo(map);
  const anomalies = L.layerGroup().addTo(map);
  const state = { roughnessServed: true, controller: null, anomalies: new Map(),
    stretches: new Map(), loads: 0 };

  function box(html, position, className) {
    const control = L.control({ position });
    control.onAdd = () => L.DomUtil.create("div", `pt-box ${className}`);
    control.addTo(map);
    control.getContainer().innerHTML = html;
    return control.getContainer();
  }
  const count = box("loading...", "topright", "pt-count");
  const legend = box("", "bottomright", "pt-legend");

  function drawLegend() {
    const symbol = (type) => `<div><span class="pt-symbol pt-${type}"></span>${NAMES[type]}s</div>`;
    let html = "<h4>Anomalies</h4>" + symbol("speed_bump") + symbol("pothole") +
      "<div>size: height (or jolt felt)</div>" +
      '<div><span class="pt-symbol pt-pothole pt-faded"></span>possibly repaired</div>';
    if (state.roughnessServed) {
      html += "<h4>Roughness, IRI (m/km)</h4>" + IRI_CLASSES.map(([, colour, label]) =>
        `<div><span class="pt-ramp" style="background:${colour}"></span>${label}</div>`).join("");
    }
    legend.innerHTML = html;
  }

  const escape = (text) => String(text).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);

  // How a property is shown: its label and its value in the unit a person reads
  const SHOWN = {
    height_m: ["height", (v) => `${(100 * v).toFixed(1)} cm`],
    length_m: ["length", (v) => `${(100 * v).toFixed(0)} cm`],
    severity_mps2: ["jolt felt", (v) => `${v.toFixed(1)} m/s²`],
    height_resolved: ["height from the profile", (v) => (v ? "yes" : "no, from the jolt")],
    observations: ["trips that saw it", String], devices: ["devices", String],
    confidence: ["confidence", (v) => `${Math.round(100 * v)} %`],
    iri_m_per_km: ["IRI", (v) => `${v.toFixed(1)} m/km`],
    spread: ["spread of its trips", (v) => `${v.toFixed(1)} m/km`],
    heading_deg: ["heading", (v) => `${Math.round(v)}°`],
    status: ["status", (v) => v.replace(/_/g, " ")],
    misses: ["trips over it that felt nothing", String],
  };
  // a stretch of road is metres long, and seen by trips
  const STRETCH_SHOWN = { ...SHOWN, length_m: ["length", (v) => `${Math.round(v)} m`] };

  function table(props, shown = SHOWN) {
    const rows = Object.entries(props).filter(([k, v]) => v !== null && typeof v !== "object"
      && k !== "id" && k !== "type").map(([k, v]) => {
      const [label, show] = shown[k] || [k.replace(/_/g, " "), String];
      return `<tr><td>${escape(label)}</td><td>${escape(show(v))}</td></tr>`;
    });
    return `<table class="pt-props">${rows.join("")}</table>`;
  }

  function anomalyPopup(feature) {
    const p = feature.properties;
    const img = `<img class="pt-profile" alt="profile of the road across it" width="420"
      height="230" src="v1/anomalies/${encodeURIComponent(feature.id)}/profile.png">`;
    return `<h4>${NAMES[p.type] || escape(p.type)} ${escape(feature.id)}</h4>${table(p)}${img}`;
  }

  // [lat, lng] of a Point, or of the middle of a LineString (an anomaly from start to end)
  function centre(geometry) {
    const c = geometry.type === "Point" ? geometry.coordinates
      : geometry.coordinates[Math.floor(geometry.coordinates.length / 2)];
    if (geometry.type === "LineString" && geometry.coordinates.length % 2 === 0) {
      const a = geometry.coordinates[geometry.coordinates.length / 2 - 1];
      return [(a[1] + c[1]) / 2, (a[0] + c[0]) / 2];
    }
    return [c[1], c[0]];
  }

  function symbolSize(p) {
    const cm = Math.abs(p.height_m || 0) * 100;
    const size = p.height_resolved === false && p.severity_mps2 ? 8 + 1.5 * p.severity_mps2
      : 8 + 2 * cm;
    return Math.round(Math.min(30, Math.max(10, size)));
  }

  // An anomaly's layers: its segment of road (when it is a LineString) and its symbol.
  function drawAnomaly(feature) {
    const p = feature.properties;
    const popup = () => anomalyPopup(feature);
    const layers = [];
    if (feature.geometry.type === "LineString") {
      layers.push(L.geoJSON(feature, { style: { color: COLOURS[p.type], weight: 4 } })
        .bindPopup(popup, { minWidth: 420, maxWidth: 460 }));
    }
    const size = symbolSize(p);
    const classes = `pt-symbol pt-${p.type}${p.status === "possibly_repaired" ? " pt-faded" : ""}`;
    const icon = L.divIcon({ className: "", iconSize: [size, size],
      html: `<div class="${classes}" style="width:${size}px;height:${size}px"
        data-id="${escape(feature.id)}"></div>` });
    const marker = L.marker(centre(feature.geometry), { icon, title: NAMES[p.type] });
    marker.feature = feature;
    layers.push(marker.bindPopup(popup, { minWidth: 420, maxWidth: 460 }));
    return layers;
  }

  function iriColour(iri) {
    return IRI_CLASSES.find(([upper]) => iri < upper)[1];
  }

  function drawStretch(feature) {
    const p = feature.properties;
    const style = { color: iriColour(p.iri_m_per_km), weight: 6, opacity: 0.85,
      className: "pt-stretch" };
    return [L.geoJSON(feature, { style })
      .bindPopup(`<h4>Roughness</h4>${table(p, STRETCH_SHOWN)}`)];
  }

  // The features drawn in a group, by id: a reload keeps those still the same (and a popup
  // open on one, which the map's pan to show it would otherwise close), draws the new and
  // the changed ones, and takes away the others.
  function update(group, drawn, features, draw) {
    const now = new Map(features.map((f) => [f.id, JSON.stringify(f)]));
    for (const [id, entry] of drawn) {
      if (now.get(id) !== entry.json) {
        entry.layers.forEach((layer) => group.removeLayer(layer));
        drawn.delete(id);
      }
    }
    for (const f of features) {
      if (!drawn.has(f.id)) {
        const layers = draw(f);
        layers.forEach((layer) => group.addLayer(layer));
        drawn.set(f.id, { json: now.get(f.id), layers });
      }
    }
  }

  // Every page of a layer's features in the box, following the next links; null when the
  // route is not served (404), {error} with the service's sentence for another refusal.
  async function fetchAll(path, bbox, signal) {
    let url = new URL(`${path}?bbox=${bbox}&limit=${PAGE_SIZE}`, document.baseURI);
    const features = [];
    let matched = 0;
    while (url && features.length < MAX_FEATURES) {
      const r = await fetch(url, { signal, headers: { Accept: "application/geo+json" } });
      if (r.status === 404) return null;
      const body = await r.json();
      if (!r.ok) {
        const why = body.detail || `${path} answered ${r.status}`;
        return { error: body.field === "bbox" ? `Zoom in to see the features. ${why}` : why };
      }
      features.push(...body.features);
      matched = body.numberMatched;
      const next = (body.links || []).find((l) => l.rel === "next");
      url = next ? new URL(next.href, document.baseURI) : null;
    }
    return { features, matched };
  }

  async function load() {
    if (state.controller) state.controller.abort();
    const controller = (state.controller = new AbortController());
    document.body.dataset.state = "loading";
    const b = map.getBounds();
    const clamp = (x, limit) => Math.max(-limit, Math.min(limit, x)).toFixed(6);
    const bbox = [clamp(b.getWest(), 180), clamp(b.getSouth(), 90), clamp(b.getEast(), 180),
      clamp(b.getNorth(), 90)].join(",");
    try {
      const [found, stretches] = await Promise.all([
        fetchAll("v1/anomalies", bbox, controller.signal),
        state.roughnessServed ? fetchAll("v1/roughness", bbox, controller.signal) : null,
      ]);
      if (stretches === null && state.roughnessServed) {
        state.roughnessServed = false; // this service has no roughness layer
        drawLegend();
      }
      const problem = (found && found.error) || (stretches && stretches.error);
      update(anomalies, state.anomalies, (found && found.features) || [], drawAnomaly);
      update(roughness, state.stretches, (stretches && stretches.features) || [], drawStretch);
      showCount(found, stretches, problem);
      state.loads += 1;
      document.body.dataset.state = "ready";
    } catch (err) {
      if (err.name === "AbortError") return;
      count.textContent = "The service cannot be reached.";
      count.classList.add("pt-warn");
      document.body.dataset.state = "failed";
    }
  }

  function showCount(found, stretches, problem) {
    const part = (result, noun) => {
      if (!result || !result.features) return "";
      const n = result.features.length;
      return `${n}${n < result.matched ? ` of ${result.matched}` : ""} ${noun}`;
    };
    const parts = [part(found, "anomalies"), part(stretches, "stretches of road")];
    count.textContent = problem || `${parts.filter(Boolean).join(", ")} shown`;
    count.classList.toggle("pt-warn", Boolean(problem));
  }

  let timer = null;
  map.on("moveend", () => { clearTimeout(timer); timer = setTimeout(load, 150); });
  drawLegend();
  load();
  // for people and tests at the browser's console
  window.pavetrace = {
    map, anomalies, roughness, reload: load, get loads() { return state.loads; },
  };
})();
