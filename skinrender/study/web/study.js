/*
 * The survey of a skinrender perception study, on jsPsych 8 (de Leeuw 2015, Behav. Res. Methods 47:1-12;
 * de Leeuw, Gilbert & Luchterhandt 2023, J. Open Source Softw. 8(85):5351).
 *
 * The design is McDuff & Nowara 2021 ("Warm Bodies", CHI 2021, Sec. "Experiments"): three clips of one face side by
 * side (positions counterbalanced by `skinrender study build`, skinrender/study/trials.py), a forced choice on five
 * items adapted from GodSpeed (Bartneck et al. 2009), an arousal item, an optional open question, plus attention
 * checks (instructed-response items, Oppenheimer et al. 2009) and a completion code.
 *
 * trials.json names the clips by opaque ids only; which condition an id is lives in the study's private folder.
 * Link parameters: ?list=K picks the trial list (give participant k the list k mod n); the participant id is
 * ?PROLIFIC_PID=, ?workerId= or ?pid=, else drawn here.  The answers are one CSV (skinrender/study/results.py,
 * one row per answer), offered for download and POSTed to "results" (what `skinrender study serve` accepts);
 * a page that defines window.skinrenderSubmit(csv, participantId) (e.g. for JATOS) submits through it instead.
 *
 * Nothing from the link or from trials.json reaches the page as markup: values inside the HTML strings jsPsych
 * takes are escaped (srEscape; a prompt keeps only its <b> emphasis), and the last page is built from DOM nodes
 * with text content.  `skinrender study serve` adds a Content-Security-Policy without 'unsafe-inline', so this
 * file is the only script besides jsPsych: keep index.html free of inline script and on* attributes.
 */
"use strict";

const SR_POSITIONS = ["left", "middle", "right"];
const SR_COLUMNS = ["study_id", "participant_id", "list_index", "trial_index", "trial_id", "block", "face", "left",
  "middle", "right", "item", "response", "chosen", "expected", "rt_ms"];
/* Largest drift (s) between clips before a follower is moved to the leader's time. */
const SR_MAX_DRIFT_S = 0.05;

const BLOCK_INTROS = {
  "forced-choice": "You will see three videos of the same person side by side. Watch them, then choose which " +
    "person appears most natural, lifelike, animated, conscious and alive. There are no right or wrong answers: " +
    "go with your impression.",
  "ablation": "Again three videos of the same person side by side. Choose which person appears most natural, " +
    "lifelike, animated, conscious and alive.",
  "arousal": "Now choose which of the three videos shows the person who appears most physiologically aroused.",
};

/* Text as HTML text or attribute value: & < > " ' as entities. */
function srEscape(v) {
  const entities = { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" };
  return String(v === undefined || v === null ? "" : v).replace(/[&<>"']/g, (c) => entities[c]);
}

/* A prompt of trials.json as HTML: escaped, then its <b>...</b> emphasis (ITEM_PROMPTS) restored. */
function srPromptHtml(prompt) {
  return srEscape(prompt).replace(/&lt;b&gt;(.*?)&lt;\/b&gt;/g, "<b>$1</b>");
}

/* The participant id as a file name: what `skinrender study serve` keeps of it (skinrender/study/serve.py). */
function srFileStem(pid) {
  return Array.from(String(pid), (c) => (/^[A-Za-z0-9_-]$/.test(c) ? c : "_")).join("").slice(0, 64) || "participant";
}

function srRandomId() {
  const a = new Uint8Array(8);
  crypto.getRandomValues(a);
  return Array.from(a, (b) => b.toString(16).padStart(2, "0")).join("");
}

function srCsv(rows) {
  const q = (v) => '"' + String(v === undefined || v === null ? "" : v).replace(/"/g, '""') + '"';
  return [SR_COLUMNS.map(q).join(",")].concat(rows.map((r) => SR_COLUMNS.map((c) => q(r[c])).join(","))).join("\r\n") + "\r\n";
}

/* Play the clips together and keep them together: all start when all can play through, restart together when the
 * first ends (no `loop` attribute: independent loops drift), and a follower that drifts is moved to the leader. */
function srSyncPlay(videos) {
  let stopped = false;
  const leader = videos[0];
  const ready = (v) => (v.readyState >= 4 ? Promise.resolve() :
    new Promise((res) => v.addEventListener("canplaythrough", res, { once: true })));
  /* play() is refused where autoplay is not allowed (the clips are muted, which browsers allow) and rejected when a
   * pause interrupts it (a restart, the trial's end): then a click on the clips starts them. */
  const playAll = () => {
    videos.forEach((v) => { v.pause(); v.currentTime = 0; });
    return Promise.all(videos.map((v) => v.play())).catch((e) => {
      if (!stopped && e.name === "NotAllowedError") videos[0].closest(".sr-videos").addEventListener("click", playAll, { once: true });
    });
  };
  const tick = () => {
    if (stopped) return;
    if (!leader.paused && !leader.ended) {
      for (const v of videos.slice(1)) {
        if (!v.ended && Math.abs(v.currentTime - leader.currentTime) > SR_MAX_DRIFT_S) v.currentTime = leader.currentTime;
      }
    }
    requestAnimationFrame(tick);
  };
  leader.addEventListener("ended", () => { if (!stopped) playAll(); });
  Promise.all(videos.map(ready)).then(() => { if (!stopped) playAll().then(() => requestAnimationFrame(tick)); });
  return () => { stopped = true; videos.forEach((v) => v.pause()); };
}

function srVideosHtml(trial, jsPsych) {
  return '<div class="sr-videos" data-trial-id="' + srEscape(trial.trial_id) + '">' + SR_POSITIONS.map((p) => {
    const file = "stimuli/" + trial.positions[p] + ".webm";
    const src = jsPsych.pluginAPI.getVideoBuffer(file) || file;
    return '<figure><video muted playsinline preload="auto" data-position="' + p + '" data-stimulus="' +
      srEscape(trial.positions[p]) + '" src="' + srEscape(src) + '"></video><figcaption>' + p[0].toUpperCase() +
      p.slice(1) + "</figcaption></figure>";
  }).join("") + "</div>";
}

function srItemsHtml(trial, prompts) {
  const head = "<tr><th></th>" + SR_POSITIONS.map((p) => "<th>" + p[0].toUpperCase() + p.slice(1) + "</th>").join("") + "</tr>";
  const rows = trial.items.map((item) => {
    const prompt = item === "attention"
      ? "To show that you are reading the questions, please choose the <b>" + srEscape(String(trial.expected).toUpperCase()) +
        "</b> video here."
      : srPromptHtml(prompts[item]);
    const name = srEscape(item);
    return '<tr><td class="sr-prompt">' + prompt + "</td>" + SR_POSITIONS.map((p) =>
      '<td><input type="radio" required name="' + name + '" value="' + p + '" aria-label="' + name + " " + p + '"></td>').join("") + "</tr>";
  });
  return '<table class="sr-items">' + head + rows.join("") + "</table>";
}

function srChoiceTrial(trial, index, ctx) {
  let stop = null;
  return {
    type: jsPsychSurveyHtmlForm,
    html: () => srVideosHtml(trial, ctx.jsPsych) + srItemsHtml(trial, ctx.study.prompts),
    button_label: "Next",
    on_load: () => { stop = srSyncPlay(Array.from(document.querySelectorAll(".sr-videos video"))); },
    on_finish: (data) => {
      if (stop) stop();
      for (const item of trial.items) {
        const response = data.response[item];
        ctx.rows.push(Object.assign(ctx.base(index, trial), {
          item, response, chosen: trial.positions[response], expected: trial.expected || "", rt_ms: Math.round(data.rt),
        }));
      }
    },
  };
}

function srIntro(html, label) {
  return { type: jsPsychHtmlButtonResponse, stimulus: '<div class="sr-text">' + html + "</div>", choices: [label] };
}

function srConsent(ctx) {
  return {
    type: jsPsychHtmlButtonResponse,
    stimulus: '<div class="sr-text"><h2>Consent</h2><p>This study is about how people perceive faces in short ' +
      "videos. It takes about 15 minutes. You will watch silent videos and choose between them. Your answers are " +
      "recorded anonymously with a random identifier. Taking part is voluntary and you may stop at any time by " +
      "closing this page. <i>(Researchers: replace this text with the consent form your ethics board approved, in " +
      "study.js.)</i></p><p>Do you agree to take part?</p></div>",
    choices: ["I agree", "I do not agree"],
    on_finish: (data) => { if (data.response !== 0) { ctx.consented = false; ctx.jsPsych.abortExperiment(
      '<div class="sr-text"><p>You did not consent, so the study ends here. You may close this page.</p></div>'); } },
  };
}

function srOpenQuestion(ctx) {
  return {
    type: jsPsychSurveyText,
    questions: [{ prompt: "What did you notice about the people in the videos that helped you choose between them? " +
      "(optional)", name: "open", rows: 4, required: false }],
    on_finish: (data) => {
      ctx.rows.push(Object.assign(ctx.base(ctx.list.trials.length, { trial_id: "open", block: "open", face: "",
        positions: {} }), { item: "open", response: data.response.open || "", chosen: "", expected: "",
        rt_ms: Math.round(data.rt) }));
    },
  };
}

async function srSubmit(csv, pid) {
  if (typeof window.skinrenderSubmit === "function") return window.skinrenderSubmit(csv, pid);
  if (location.protocol === "file:") throw new Error("opened as a file");
  const r = await fetch("results", { method: "POST", headers: { "Content-Type": "text/csv" }, body: csv });
  if (!r.ok) throw new Error("the server answered " + r.status);
}

/* An element with properties and children (strings become text nodes, never markup). */
function srNode(tag, props, ...children) {
  const el = Object.assign(document.createElement(tag), props);
  el.append(...children);
  return el;
}

/* The last page: the completion code (trials.json) and the download named by the participant id (the link) as text. */
function srDonePage(code, pid, url) {
  return srNode("div", { id: "sr-done", className: "sr-text" }, srNode("h2", {}, "Thank you!"),
    srNode("p", {}, "Your completion code is ", srNode("b", { id: "completion-code" }, String(code)), "."),
    srNode("p", { id: "upload-status" }, "Saving your answers..."),
    srNode("p", {}, srNode("a", { id: "download", href: url, download: srFileStem(pid) + ".csv" },
      "Download your answers (CSV)")));
}

function srFinish(ctx) {
  if (!ctx.consented) return;
  const csv = srCsv(ctx.rows);
  const url = URL.createObjectURL(new Blob([csv], { type: "text/csv" }));
  ctx.jsPsych.getDisplayElement().replaceChildren(srDonePage(ctx.study.completion_code, ctx.pid, url));
  window.skinrenderCsv = csv;
  srSubmit(csv, ctx.pid).then(() => {
    document.getElementById("upload-status").textContent = "Your answers were saved.";
    document.getElementById("upload-status").dataset.state = "saved";
  }, (e) => {
    document.getElementById("upload-status").textContent = "Your answers could not be saved here (" + e.message +
      "): please download them and send the file to the researchers.";
    document.getElementById("upload-status").dataset.state = "failed";
  });
}

function srTimeline(ctx) {
  const files = new Set();
  ctx.list.trials.forEach((t) => SR_POSITIONS.forEach((p) => files.add("stimuli/" + t.positions[p] + ".webm")));
  const timeline = [
    { type: jsPsychPreload, video: Array.from(files), show_detailed_errors: true, max_load_time: 300000,
      message: "<p>Loading the videos...</p>" },
    srConsent(ctx),
    srIntro("<h2>Instructions</h2><p>On each page you will see three silent videos of the same person, playing " +
      "side by side, and a few questions. For each question choose one of the three videos (left, middle or " +
      "right). Please watch the videos before you answer; some questions check that you are reading them.</p>", "Start"),
  ];
  let experiment = null;
  ctx.list.trials.forEach((t, i) => {
    if (t.block !== "attention" && t.block !== experiment) {
      experiment = t.block;
      timeline.push(srIntro("<p>" + (BLOCK_INTROS[experiment] || "") + "</p>", "Continue"));
    }
    timeline.push(srChoiceTrial(t, i, ctx));
  });
  timeline.push(srOpenQuestion(ctx));
  return timeline;
}

async function srMain() {
  const study = await (await fetch("trials.json", { cache: "no-store" })).json();
  const params = new URLSearchParams(location.search);
  const pid = params.get("PROLIFIC_PID") || params.get("workerId") || params.get("pid") || srRandomId();
  let listIndex = parseInt(params.get("list"), 10);
  if (!(listIndex >= 0)) listIndex = crypto.getRandomValues(new Uint32Array(1))[0] % study.lists.length;
  listIndex %= study.lists.length;
  const ctx = { study, pid, list: study.lists[listIndex], rows: [], consented: true };
  ctx.base = (index, t) => ({
    study_id: study.study_id, participant_id: pid, list_index: listIndex, trial_index: index, trial_id: t.trial_id,
    block: t.block, face: t.face, left: t.positions.left || "", middle: t.positions.middle || "",
    right: t.positions.right || "",
  });
  ctx.jsPsych = initJsPsych({ on_finish: () => srFinish(ctx) });
  window.skinrenderStudy = ctx;
  await ctx.jsPsych.run(srTimeline(ctx));
}

window.addEventListener("load", srMain);
