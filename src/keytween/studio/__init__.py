"""keytween studio: a local web app for generating and editing motions (`keytween serve`)."""

from keytween.extras import require

require("studio", "keytween studio")
