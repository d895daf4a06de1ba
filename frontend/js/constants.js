// The knee model's ligament bundles, in the order the plan's heat map shows them.

export const LIGAMENTS = ["aACL", "pACL", "aPCL", "pPCL", "aMCL", "iMCL", "pMCL", "aDMCL", "pDMCL", "LCL"];
