#!/usr/bin/env bash
# CI: build the documentation site (mkdocs.yml) with every warning an error, into a temporary
# folder. Installs the docs extra into the current (virtual) environment.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet -e ".[docs]"
site="$(mktemp -d)"
log="$site.log"
trap 'rm -rf "$site" "$log"' EXIT
export NO_MKDOCS_2_WARNING=1
start=$SECONDS
if ! mkdocs build --strict --site-dir "$site" >"$log" 2>&1; then
    cat "$log"
    echo "docs: mkdocs build --strict failed" >&2
    exit 1
fi
# Link problems are reported at "info" level (mkdocs.yml) only because results.md, timing.md and
# campaigns.md link repository files outside docs/; on any other page they are errors.
if grep -E "Doc file '[^']+' contains" "$log" \
    | grep -vE "Doc file '(results|timing|campaigns|hqp)\.md' contains a link '\.\./"; then
    echo "docs: broken links (above) in pages of the site" >&2
    exit 1
fi
echo "docs: site built in $((SECONDS - start)) s ($(find "$site" -name '*.html' | wc -l) pages)"
