// The knee model's ligament bundles, in the order the plan's heat map shows them.

export const LIGAMENTS = ["aACL", "pACL", "aPCL", "pPCL", "aMCL", "iMCL", "pMCL", "aDMCL", "pDMCL", "LCL"];

// The examination's tests (the backend's protocols.stress.TESTS; a browser test checks this
// table against the API's schemas): what each applies and reads, its usual flexion, and the
// load levels its entry rows start with (protocols.stress.default_levels).
const TRANSLATION_DEVICES = ["KT-1000", "KT-2000", "Rolimeter", "other", "unspecified"];
const ROTATION_DEVICES = ["instrumented", "navigation", "other", "unspecified"];
const force = (reading, label) => ({ load: "force_n", loadLabel: "Force (N)", reading, readingLabel: label, devices: TRANSLATION_DEVICES, levels: [0, 30, 67, 89, 134] });
const moment = (label, levels) => ({ load: "moment_nm", loadLabel: "Moment (N·m)", reading: "rotation_deg", readingLabel: label, devices: ROTATION_DEVICES, levels });
const VARUS_VALGUS_NM = [0, 2.5, 5, 7.5, 10];
const ROTATION_NM = [0, 1, 2, 3, 4, 5];
export const EXAM_KINDS = {
  lachman: { label: "Lachman", flexion: 25, minPoints: 3, ...force("anterior_translation_mm", "Anterior translation (mm)") },
  anterior_drawer: { label: "Anterior drawer", flexion: 90, minPoints: 2, ...force("anterior_translation_mm", "Anterior translation (mm)") },
  posterior_drawer: { label: "Posterior drawer", flexion: 90, minPoints: 2, ...force("posterior_translation_mm", "Posterior translation (mm)") },
  varus_stress: { label: "Varus stress", flexion: 30, minPoints: 2, ...moment("Varus opening (°)", VARUS_VALGUS_NM) },
  valgus_stress: { label: "Valgus stress", flexion: 30, minPoints: 2, ...moment("Valgus opening (°)", VARUS_VALGUS_NM) },
  internal_rotation: { label: "Internal rotation", flexion: 90, minPoints: 2, ...moment("Internal rotation (°)", ROTATION_NM) },
  external_rotation: { label: "External rotation", flexion: 90, minPoints: 2, ...moment("External rotation (°)", ROTATION_NM) },
};
