"""Files in and out: scenarios, the key schema, outputs, reports and figures (floor 5)."""
