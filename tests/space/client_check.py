"""Run by the Space's own Python (gradio_client comes with gradio): compute through a running
failbench_ba Space server with the real client, both ways in, and print one JSON line.

    python client_check.py URL PREDICTIONS_JSONL COLUMNS_JSON [REFUSALS_JSON]

COLUMNS_JSON holds {"predictions": [...], "references": [...], "subsets": [...]}, pasted into
the Columns tab one value per line. REFUSALS_JSON lists {"file": ..., "config": ... or null}
uploads to the file tab; each one's error (or null when it was scored) is printed under
"refusals".
"""

from __future__ import annotations

import json
import sys

import gradio_client
from gradio_client import Client, handle_file

url, predictions, columns = sys.argv[1], sys.argv[2], json.loads(open(sys.argv[3]).read())
cases = json.loads(open(sys.argv[4]).read()) if len(sys.argv) > 4 else []
client = Client(url, verbose=False)
file_table, file_results = client.predict(
    handle_file(predictions), "wrong", 0, None, api_name="/score_file"
)
boot_table, boot_results = client.predict(
    handle_file(predictions), "exclude", 200, None, api_name="/score_file"
)
refusals = []
for case in cases:
    config = handle_file(case["config"]) if case.get("config") else None
    try:
        client.predict(handle_file(case["file"]), "wrong", 0, config, api_name="/score_file")
        refusals.append(None)
    except Exception as exc:  # the app's gr.Error, as the client raises it
        refusals.append(str(exc))
cols_table, cols_results = client.predict(
    *("\n".join(str(v) for v in columns[k]) for k in ("predictions", "references", "subsets")),
    "wrong",
    0,
    api_name="/score_columns",
)
try:
    client.predict(
        "success\nmaybe", "failure\nsuccess", "phail\nphail", "wrong", 0, api_name="/score_columns"
    )
    bad = None
except Exception as exc:  # the app's gr.Error, as the client raises it
    bad = str(exc)
print(
    json.dumps(
        {
            "client": gradio_client.__version__,
            "file": {"table": file_table, "results": file_results},
            "bootstrap": {"table": boot_table, "results": boot_results},
            "columns": {"table": cols_table, "results": cols_results},
            "bad": bad,
            "refusals": refusals,
        }
    )
)
