#!/bin/sh
# USB gadget of the PatternTrack module (Pi Zero 2 W, dwc2 in peripheral mode):
# one composite device with a CDC-ACM serial function (/dev/ttyGS0) and a
# vendor-defined HID function (/dev/hidg0) whose input and output reports are
# REPORT_BYTES long (1024 at high speed, the default; 64 for a full-speed host;
# the wire protocol fragments messages into them, sdk/wire/PROTOCOL.md).
#
#   usb-gadget.sh up [1024|64]    create and bind the gadget (needs root, configfs)
#   usb-gadget.sh down            unbind and remove it
#
# Runs under /bin/sh (dash on Raspberry Pi OS): POSIX only, and the report
# descriptor is written with octal escapes (dash's printf has no \x).
# The USB device controller (dwc2) can appear after this runs at boot: `up`
# waits for it up to PT_UDC_WAIT_S seconds (default 30) and fails after that,
# and the unit retries. Needs "dtoverlay=dwc2,dr_mode=peripheral" in
# /boot/firmware/config.txt. PT_CONFIGFS and PT_UDC_CLASS override the
# configfs mount point and /sys/class/udc (the tests' fake trees).
set -eu
CONFIGFS=${PT_CONFIGFS:-/sys/kernel/config}
UDC_CLASS=${PT_UDC_CLASS:-/sys/class/udc}
UDC_WAIT_S=${PT_UDC_WAIT_S:-30}
G=$CONFIGFS/usb_gadget/patterntrack
ACTION=${1:-up}
REPORT_BYTES=${2:-1024}

down() {
  [ -d "$G" ] || return 0
  echo "" > "$G/UDC" 2>/dev/null || true
  rm -f "$G/configs/c.1/acm.usb0" "$G/configs/c.1/hid.usb0"
  rmdir "$G/configs/c.1/strings/0x409" "$G/configs/c.1" 2>/dev/null || true
  rmdir "$G/functions/acm.usb0" "$G/functions/hid.usb0" 2>/dev/null || true
  rmdir "$G/strings/0x409" "$G" 2>/dev/null || true
}

# HID report descriptor: vendor page 0xFF00, one input and one output report
# of REPORT_BYTES bytes, no report id (27 bytes for 64-byte reports, 29 for
# 1024). Octal escapes: the only byte escapes POSIX printf (and dash) knows.
#   06 00 ff  Usage Page (vendor 0xFF00)     09 01  Usage (1)
#   a1 01     Collection (application)       15 00  Logical Minimum (0)
#   26 ff 00  Logical Maximum (255)          75 08  Report Size (8 bits)
#   95 40 | 96 00 04  Report Count (64 | 1024)
#   09 01 81 02  Usage, Input (data, variable, absolute)
#   (count) 09 01 91 02  Usage, Output (data, variable, absolute)   c0  End Collection
report_count() {
  case "$REPORT_BYTES" in
    64) printf '\225\100' ;;
    1024) printf '\226\000\004' ;;
  esac
}
report_descriptor() {
  printf '\006\000\377\011\001\241\001\025\000\046\377\000\165\010'
  report_count
  printf '\011\001\201\002'
  report_count
  printf '\011\001\221\002\300'
}

# Name of the first USB device controller, waiting up to UDC_WAIT_S seconds
# for one to appear (dwc2 probes late on some boots).
wait_for_udc() {
  waited=0
  while :; do
    for udc in "$UDC_CLASS"/*; do
      [ -e "$udc" ] && { basename "$udc"; return 0; }
    done
    [ "$waited" -ge "$UDC_WAIT_S" ] && return 1
    sleep 1
    waited=$((waited + 1))
  done
}

up() {
  case "$REPORT_BYTES" in
    64 | 1024) ;;
    *) echo "usb-gadget.sh: report size must be 64 or 1024, not '$REPORT_BYTES'" >&2; exit 2 ;;
  esac
  modprobe libcomposite
  mountpoint -q "$CONFIGFS" || mount -t configfs none "$CONFIGFS"
  down
  mkdir -p "$G"
  cd "$G"
  echo 0x1d6b > idVendor   # Linux Foundation
  echo 0x0104 > idProduct  # multifunction composite gadget
  echo 0x0100 > bcdDevice
  echo 0x0200 > bcdUSB
  echo 0xEF > bDeviceClass     # miscellaneous: interface association (CDC + HID)
  echo 0x02 > bDeviceSubClass
  echo 0x01 > bDeviceProtocol
  mkdir -p strings/0x409
  serial=$(tr -d '\0' < /proc/device-tree/serial-number 2>/dev/null || cat /etc/machine-id 2>/dev/null || echo 0)
  echo "$serial" > strings/0x409/serialnumber
  echo "PatternTrack" > strings/0x409/manufacturer
  echo "PatternTrack module" > strings/0x409/product
  mkdir -p configs/c.1/strings/0x409
  echo "CDC-ACM + HID" > configs/c.1/strings/0x409/configuration
  echo 250 > configs/c.1/MaxPower
  mkdir -p functions/acm.usb0
  mkdir -p functions/hid.usb0
  echo 0 > functions/hid.usb0/protocol
  echo 0 > functions/hid.usb0/subclass
  echo "$REPORT_BYTES" > functions/hid.usb0/report_length
  report_descriptor > functions/hid.usb0/report_desc
  ln -s functions/acm.usb0 configs/c.1/
  ln -s functions/hid.usb0 configs/c.1/
  if ! udc=$(wait_for_udc); then
    echo "usb-gadget.sh: no USB device controller in $UDC_CLASS after ${UDC_WAIT_S} s" \
      "(dtoverlay=dwc2,dr_mode=peripheral in config.txt? dwc2 loaded?)" >&2
    exit 1
  fi
  echo "$udc" > UDC
  echo "usb-gadget.sh: gadget bound to $udc, HID reports of $REPORT_BYTES bytes"
}

case "$ACTION" in
  up) up ;;
  down) down ;;
  *) echo "usage: usb-gadget.sh up [1024|64] | down" >&2; exit 2 ;;
esac
