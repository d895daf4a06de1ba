"""The names the rest of the package refers to the knee's parts by, written once."""

# The ten ligament bundles of Table 3.1, in the table's order (the reports' columns).
LIGAMENTS = ("aACL", "pACL", "aPCL", "pPCL", "aMCL", "iMCL", "pMCL", "aDMCL", "pDMCL", "LCL")
ACL = ("aACL", "pACL")  # anteromedial and posterolateral bundles: what a tear removes
