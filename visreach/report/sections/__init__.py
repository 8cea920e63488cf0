"""The report's sections, one module each; write.SECTIONS lists them in page order."""
