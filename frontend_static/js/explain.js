// "Why the slave does not follow": the state's `explanations` (telesar.sim.explain) under
// the Live readout — joints at a limit (side, joint, which end), torque saturation, the
// reach, an active wall, the speed cap, and statuses that override tracking.

import { $, h } from "./ui.js";

const KIND_LABEL = {
  joint_limit: "joint limit",
  torque_saturation: "torque limit",
  reach: "reach",
  wall: "wall",
  speed_cap: "speed cap",
  status: "status",
};

let shown = "";

/** Show a frame's explanations (or none: hidden); only touches the DOM when they change. */
export function showExplanations(frame) {
  const box = $("#live-explain");
  if (!box) return;
  const items = Array.isArray(frame?.explanations) ? frame.explanations : [];
  const key = items.map((e) => `${e.kind}|${e.message}`).join("\n");
  if (key === shown) return;
  shown = key;
  box.hidden = items.length === 0;
  box.replaceChildren(
    h("strong", {}, "Why the slave does not follow: "),
    h(
      "ul",
      {},
      items.map((e) =>
        h(
          "li",
          { dataset: { kind: e.kind, side: e.side ?? "", joint: e.joint ?? "" } },
          h("span", { class: `tag tag-${e.kind}` }, KIND_LABEL[e.kind] ?? e.kind),
          " ",
          e.message,
        ),
      ),
    ),
  );
}
