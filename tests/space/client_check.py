"""Run by the Space's own Python (gradio_client comes with gradio): compute through a running
failbench_ba Space server with the real client, both ways in, and print one JSON line.

    python client_check.py URL PREDICTIONS_JSONL COLUMNS_JSON

COLUMNS_JSON holds {"predictions": [...], "references": [...], "subsets": [...]}, pasted into
the Columns tab one value per line.
"""

from __future__ import annotations

import json
import sys

import gradio_client
from gradio_client import Client, handle_file

url, predictions, columns = sys.argv[1], sys.argv[2], json.loads(open(sys.argv[3]).read())
client = Client(url, verbose=False)
file_table, file_results = client.predict(
    handle_file(predictions), "wrong", 0, api_name="/score_file"
)
boot_table, boot_results = client.predict(
    handle_file(predictions), "exclude", 200, api_name="/score_file"
)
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
        }
    )
)
