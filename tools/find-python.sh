#!/usr/bin/env bash
# Prints the path of a working python for the version given (e.g. 3.13), trying PATH first,
# then pyenv's installed versions (pyenv shims refuse versions that are not selected).
set -u
want=$1
for cand in "python$want" ; do
  if path=$(command -v "$cand" 2>/dev/null) && "$path" -c 'pass' 2>/dev/null; then
    echo "$path"; exit 0
  fi
done
if command -v pyenv >/dev/null 2>&1; then
  for v in $(pyenv versions --bare 2>/dev/null | grep -E "^${want//./\\.}(\.|$)" | sort -V -r); do
    path="$(pyenv root)/versions/$v/bin/python$want"
    if [ -x "$path" ] && "$path" -c 'pass' 2>/dev/null; then echo "$path"; exit 0; fi
  done
fi
echo "no working python$want found (install it, e.g. 'pyenv install $want')" >&2
exit 1
