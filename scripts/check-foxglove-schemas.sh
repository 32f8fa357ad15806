#!/usr/bin/env bash
# Validate the Foxglove messages of recordings against Foxglove's own JSON Schemas
# (@foxglove/schemas from npm, with ajv), beside the hand-written ones the files carry.
# Usage: scripts/check-foxglove-schemas.sh FILE.mcap...   (needs node/npm and scripts/py-venv.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
dir=target/foxglove-schemas
if [ ! -d "$dir/node_modules/@foxglove/schemas" ]; then
  mkdir -p "$dir"
  (cd "$dir" && npm init -y >/dev/null && npm install -s --no-audit --no-fund @foxglove/schemas@2.1.0 ajv@8)
fi
target/py-venv/bin/python - "$dir/msgs.json" "$@" <<'PY'
import collections, json, sys
from mcap.reader import make_reader
out = collections.defaultdict(list)
for path in sys.argv[2:]:
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.name.startswith("foxglove."):
                out[schema.name].append(json.loads(message.data))
json.dump(out, open(sys.argv[1], "w"))
PY
cd "$dir" && node -e '
const Ajv = require("ajv");
const schemas = require("@foxglove/schemas/jsonschema");
const msgs = require("./msgs.json");
const ajv = new Ajv({ strict: false, allErrors: true });
let bad = 0;
for (const [name, list] of Object.entries(msgs)) {
  const v = ajv.compile(schemas[name.replace("foxglove.", "")]);
  for (const m of list) if (!v(m)) { if (bad++ < 5) console.log(name, JSON.stringify(v.errors)); }
  console.log(`${name}: ${list.length} messages`);
}
console.log(bad ? `${bad} invalid` : "all valid against @foxglove/schemas 2.1.0");
process.exit(bad ? 1 : 0);
'
