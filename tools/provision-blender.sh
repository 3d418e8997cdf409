#!/usr/bin/env bash
# Provision a real Blender binary for the tests: Debian sid's Blender (5.2 LTS, on sid's
# system Python 3.14), with Xvfb and Mesa for the GUI, in a debootstrap chroot.
#
#   tools/provision-blender.sh            # prints the path of a `blender` launcher
#
# Honours BLENDER=/path/to/blender (an existing install: printed as is, nothing provisioned)
# and POSECONTROL_BLENDER_ROOT (where the chroot lives; default /var/cache/posecontrol/sid).
# The Debian mirror is the one this machine's apt sources already name. Exits 3 with the
# reason on stderr where provisioning is impossible here (not root, no apt, no mirror).
set -euo pipefail

if [[ -n "${BLENDER:-}" ]]; then
  [[ -x "$BLENDER" ]] || { echo "BLENDER=$BLENDER is not an executable" >&2; exit 2; }
  echo "$BLENDER"
  exit 0
fi

root=${POSECONTROL_BLENDER_ROOT:-/var/cache/posecontrol/sid}
launcher="$root.blender"
# The launcher runs Blender (or, as `$launcher --run CMD...`, any chroot command such as
# xvfb-run) inside the chroot, with this machine's /tmp, /work, the caller's working directory
# and the directories named in POSECONTROL_BLENDER_BINDS (colon-separated: a checkout that lives
# elsewhere, say) bound at the same paths, so file arguments mean the same inside and out.
# Written on every call, so a launcher cached by an older version of this script is replaced.
write_launcher() {
  cat >"$launcher.new" <<EOF
#!/usr/bin/env bash
set -euo pipefail
root="$root"
binds=(/proc /sys /dev /tmp)
[[ -d /work ]] && binds+=(/work)
here=\$(pwd -P)
extra=()
IFS=: read -r -a extra <<<"\${POSECONTROL_BLENDER_BINDS:-}"
for b in "\$here" "\${extra[@]}"; do
  [[ -n "\$b" && -d "\$b" ]] || continue
  b=\$(cd "\$b" && pwd -P)
  case "\$b" in /tmp|/tmp/*|/work|/work/*) ;; *) binds+=("\$b") ;; esac
done
done_binds=()
cleanup() { for ((i = \${#done_binds[@]} - 1; i >= 0; i--)); do
  umount -R "\${done_binds[i]}" 2>/dev/null || umount -l "\${done_binds[i]}" 2>/dev/null || true
done; }
trap cleanup EXIT
for b in "\${binds[@]}"; do
  mkdir -p "\$root\$b"
  if mountpoint -q "\$root\$b"; then continue; fi
  if [[ \$b == /proc ]]; then mount -t proc proc "\$root/proc"; else mount --rbind "\$b" "\$root\$b"; fi
  done_binds+=("\$root\$b")
done
if [[ "\${1:-}" == --run ]]; then shift; cmd=("\$@"); else cmd=(blender "\$@"); fi
env -i HOME=/root PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \\
  LANG=C.UTF-8 \${BLENDER_USER_RESOURCES:+BLENDER_USER_RESOURCES="\$BLENDER_USER_RESOURCES"} \\
  \${DISPLAY:+DISPLAY="\$DISPLAY"} \\
  chroot "\$root" /bin/bash -c 'cd "\$1" && shift && exec "\$@"' _ "\$here" "\${cmd[@]}"
EOF
  chmod +x "$launcher.new"
  mv -f "$launcher.new" "$launcher"
}
if [[ -x "$root/usr/bin/blender" ]]; then
  write_launcher
  echo "$launcher"
  exit 0
fi

cannot() { echo "cannot provision Blender here: $*" >&2; exit 3; }
[[ $(id -u) == 0 ]] || cannot "debootstrap and chroot need root"
command -v apt-get >/dev/null || cannot "no apt-get (not a Debian machine)"

mirror=""
for sources in /etc/apt/sources.list.d/*.sources; do
  [[ -f "$sources" ]] || continue
  mirror=$(awk '/^URIs:/ {print $2; exit}' "$sources")
  [[ -n "$mirror" && "$mirror" != *security* ]] && break
done
if [[ -z "$mirror" && -f /etc/apt/sources.list ]]; then
  mirror=$(awk '/^deb / && $2 !~ /security/ {print $2; exit}' /etc/apt/sources.list)
fi
[[ -n "$mirror" ]] || cannot "no Debian mirror named in /etc/apt/sources*"

log=$(mktemp)
trap 'rm -f "$log"' EXIT
step() { echo "provision-blender: $*" >&2; }

if ! command -v debootstrap >/dev/null; then
  step "installing debootstrap"
  { apt-get update -qq && apt-get install -y -qq debootstrap; } >"$log" 2>&1 \
    || { tail -20 "$log" >&2; cannot "apt-get install debootstrap failed"; }
fi

mounted=()
cleanup_mounts() {
  local m
  for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do
    m=${mounted[i]}
    umount -R "$m" 2>/dev/null || umount -l "$m" 2>/dev/null || true
  done
}
trap 'cleanup_mounts; rm -f "$log"' EXIT

if [[ ! -x "$root/usr/bin/apt-get" ]]; then
  step "debootstrap sid into $root (about a minute)"
  rm -rf "$root"
  mkdir -p "$(dirname "$root")"
  debootstrap --variant=minbase sid "$root" "$mirror" >"$log" 2>&1 \
    || { tail -20 "$log" >&2; cannot "debootstrap failed"; }
fi

# The mirror may be a frozen snapshot whose sid Release file is past its Valid-Until.
echo 'Acquire::Check-Valid-Until "false";' >"$root/etc/apt/apt.conf.d/99no-valid-until"
cp /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true
mount -t proc proc "$root/proc" && mounted+=("$root/proc")
mount --rbind /sys "$root/sys" && mounted+=("$root/sys")
mount --rbind /dev "$root/dev" && mounted+=("$root/dev")

step "installing Blender, Xvfb and Mesa in the chroot (about two minutes)"
packages=(blender python3-cattr python3-numpy xvfb xauth libgl1-mesa-dri libgl1 libglx-mesa0
          libegl1 libegl-mesa0 x11-apps netpbm ffmpeg python3-requests)
{ chroot "$root" apt-get update -qq \
    && DEBIAN_FRONTEND=noninteractive chroot "$root" apt-get install -y -qq \
         --no-install-recommends "${packages[@]}"; } >"$log" 2>&1 \
  || { tail -30 "$log" >&2; cannot "apt-get install in the chroot failed"; }
cleanup_mounts
mounted=()

write_launcher
step "ready: $("$launcher" --version 2>/dev/null | head -1)"
echo "$launcher"
