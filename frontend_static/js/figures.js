// The paper's figures under an experiment's result card: the server draws them from the
// experiment's latest result (GET api/experiments/NAME/figures), as in
// `telesar experiment NAME --plot DIR`; each shows as an SVG with links to its PNG, SVG and
// the CSV of the series it plots (t [s] and one column per law and line, units in the header).

import { get } from "./api.js";
import { h } from "./ui.js";

/** Add the figures of experiment `name` to its result `card` (replacing earlier ones). */
export async function showFigures(card, name) {
  card.querySelector(":scope > .exp-figures")?.remove();
  let figures;
  try {
    figures = await get(`api/experiments/${encodeURIComponent(name)}/figures`);
  } catch (err) {
    card.append(h("p", { class: "hint exp-figures" }, `figures unavailable: ${err.message}`));
    return;
  }
  if (!Array.isArray(figures) || !figures.length) return;
  const link = (href, text, download) => h("a", { href: href.replace(/^\//, ""), ...(download ? { download } : {}) }, text);
  card.append(
    h(
      "details",
      { class: "exp-figures", open: true },
      h("summary", {}, `Figures as in the paper (${figures.length}) — ours beside the paper's claim`),
      h(
        "p",
        { class: "hint" },
        "Per-law panels share one y-scale set by the 1st-99th percentile of all samples (+10 %), so an impact " +
          "spike does not squash the rest; clipped samples are counted in the panel.",
      ),
      figures.map((f) =>
        h(
          "figure",
          { class: "exp-figure", dataset: { figure: f.name } },
          h("img", { src: f.svg.replace(/^\//, ""), alt: f.title, loading: "lazy" }),
          h(
            "figcaption",
            {},
            `${f.title} · `,
            link(f.png, "PNG", `${f.name}.png`),
            " · ",
            link(f.svg, "SVG", `${f.name}.svg`),
            " · ",
            link(f.csv, "CSV of the series", `${f.name}.csv`),
          ),
        ),
      ),
    ),
  );
}
