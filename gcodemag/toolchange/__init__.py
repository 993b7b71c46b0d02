"""Tool changes in a slice: painted poles from the tools (``--poles-from-tools``) and the one-nozzle
clean-up of what a second extruder would need (:mod:`.cleaner`)."""
