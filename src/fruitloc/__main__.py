from fruitloc.cli import main

raise SystemExit(main())
