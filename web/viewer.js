"use strict";
document.getElementById("view").src = "/api/render?size=512x512&format=png";
