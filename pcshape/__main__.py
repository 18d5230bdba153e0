from pcshape.cli import main

raise SystemExit(main())
